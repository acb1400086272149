//! Grasps: candidate sampling, contacts, force closure and crops.
//!
//! The pipeline on plain clouds (`&[Pt3]` + `&[Vec3]`, wrapped once in a [`Cloud`]):
//! [`CandidateSampler`] (GPD-style hands) → [`Labeller::evaluate`] (close the fingers, Nguyen
//! test over the μ ladder, good/bad label) → closing-region crops of single views.

pub mod candidates;
pub mod closure;
pub mod cloud;
pub mod contacts;
pub mod crop;
pub mod pipeline;
pub mod quality;
pub mod scan;
pub mod surface;
pub mod views;

pub use candidates::{Candidate, CandidateConfig, CandidateSampler, CandidateStats};
pub use closure::{Contact, Label, MuLadder, Thresholds};
pub use cloud::Cloud;
pub use contacts::{close_fingers, ContactConfig, FingerContacts, GraspQuality, Labeller};
