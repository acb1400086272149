//! The integration tests, one binary (each test file a module), so CI links burn, rapier and
//! rerun once rather than once per file.

mod bag;
mod bag_db3;
mod camera;
mod cell;
mod collect;
mod collect_live;
mod crafted;
mod dataset;
mod failing_runs;
mod fuzz;
mod grasp;
mod guards;
mod killed;
mod killed_table;
mod learn;
mod merge;
mod mesh;
mod operator_trial;
mod outputs;
mod plan;
mod push;
mod recon;
mod safety;
mod scene_cli;
mod six_dof;
mod tidy;
mod timed_line;
mod trial;
mod urdf_arm;
mod wrong_successes;
