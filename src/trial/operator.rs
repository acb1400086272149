//! Grasp trials on a cell without simulator truth (a real arm): the operator is the judge.
//! Each attempt moves the arm to its home (view) pose, captures one frame, plans, executes the
//! chosen grasp through the [`Robot`] trait behind the safety layer, asks the operator for the
//! verdict, then opens the gripper over a drop pose and goes home again. Refusals of the safety
//! layer, unreachable poses and motion errors are recorded as failures (with their message)
//! without a question, the arm stopped; the questions come from an [`Operator`] ([`Console`]
//! reads them from any `BufRead`, so tests script the answers). Results are the same
//! `results.json` / `results.md` as the simulated experiments, rewritten after every attempt.

use crate::collect::capture::{move_in_steps, move_joints_in_steps};
use crate::error::{Error, Result};
use crate::grasp::GripperGeometry;
use crate::hardware::safety::Safe;
use crate::hardware::Robot;
use crate::math::{frame_from_xy, Iso3, Vec3};
use crate::plan::GraspPlanner;
use crate::robot::RobotModel;
use crate::trial::executor::{execute, waypoint, ExecConfig, Grasp, Phase};
use crate::trial::experiment::{results_markdown, summarise, Attempt, ExperimentConfig, Results};
use crate::trial::judge::{Failure, Verdict};
use std::io::{BufRead, Write};
use std::path::Path;

/// An answer, or the operator asking to end the run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Reply<T> {
    /// The answer.
    Answer(T),
    /// `q` (or the end of the input): end the run; the results so far are kept.
    Quit,
}

/// The operator's verdict on an attempt that ran to the end of the hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// The object was lifted and held, and nothing else was touched.
    Success,
    /// Nothing ended up in the gripper, or it never left the table.
    Slipped,
    /// Lifted, then lost during the hold.
    DroppedInHold,
    /// The arm or gripper touched another object.
    TouchedOther,
}

impl Outcome {
    fn failure(self) -> Option<Failure> {
        match self {
            Outcome::Success => None,
            Outcome::Slipped => Some(Failure::Slipped),
            Outcome::DroppedInHold => Some(Failure::DroppedInHold),
            Outcome::TouchedOther => Some(Failure::TouchedOther),
        }
    }
}

/// An object the operator placed: its name and, optionally, its category (fruit, box, column).
pub type NamedObject = (String, Option<String>);

/// What the trial loop asks and tells the person at the cell.
pub trait Operator {
    /// Tells the operator something (progress, automatic verdicts).
    fn say(&mut self, msg: &str) -> Result<()>;
    /// The verdict on an attempt (held and lifted); `hints` are shown first.
    fn judge(&mut self, attempt: &str, hints: &[String]) -> Result<Reply<Outcome>>;
    /// A count, e.g. of the objects on the table; `default` is taken for an empty answer.
    fn count(&mut self, question: &str, default: Option<usize>) -> Result<Reply<usize>>;
    /// The object placed for a single-target set: `name [category]`, or `None` (an empty
    /// answer) when there are no more objects in this set.
    fn object(&mut self, set: usize) -> Result<Reply<Option<NamedObject>>>;
    /// Waits until the operator has done what `prompt` asks (an empty answer).
    fn confirm(&mut self, prompt: &str) -> Result<Reply<()>>;
}

/// An [`Operator`] on a text console: questions to `output`, answers read line by line from
/// `input` (stdin in the CLI, a `Cursor` in tests). The end of the input is a quit.
pub struct Console<B: BufRead, W: Write> {
    input: B,
    output: W,
}

impl<B: BufRead, W: Write> Console<B, W> {
    /// A console reading answers from `input` and writing questions to `output`.
    pub fn new(input: B, output: W) -> Self {
        Console { input, output }
    }

    fn out(&mut self, text: &str) -> Result<()> {
        self.output
            .write_all(text.as_bytes())
            .and_then(|_| self.output.flush())
            .map_err(|e| Error::io("operator console", e))
    }

    /// Asks `question` until `parse` accepts the answer; `None` from `read` at the end of input.
    fn ask<T>(
        &mut self,
        question: &str,
        parse: impl Fn(&str) -> std::result::Result<T, String>,
    ) -> Result<Reply<T>> {
        loop {
            self.out(&format!("{question} "))?;
            let mut line = String::new();
            let n = self
                .input
                .read_line(&mut line)
                .map_err(|e| Error::io("operator input", e))?;
            if n == 0 {
                self.out("\n(end of input: quitting)\n")?;
                return Ok(Reply::Quit);
            }
            let a = line.trim();
            if a.eq_ignore_ascii_case("q") || a.eq_ignore_ascii_case("quit") {
                return Ok(Reply::Quit);
            }
            match parse(a) {
                Ok(v) => return Ok(Reply::Answer(v)),
                Err(why) => self.out(&format!("{why}\n"))?,
            }
        }
    }
}

impl<B: BufRead, W: Write> Operator for Console<B, W> {
    fn say(&mut self, msg: &str) -> Result<()> {
        self.out(&format!("{msg}\n"))
    }

    fn judge(&mut self, attempt: &str, hints: &[String]) -> Result<Reply<Outcome>> {
        for h in hints {
            self.out(&format!("  hint: {h}\n"))?;
        }
        let q = format!(
            "{attempt}: success? [y]es / [n]o: slipped / [d]ropped in hold / [t]ouched another \
             object / [q]uit:"
        );
        self.ask(&q, |a| match a.to_ascii_lowercase().as_str() {
            "y" | "yes" => Ok(Outcome::Success),
            "n" | "no" => Ok(Outcome::Slipped),
            "d" => Ok(Outcome::DroppedInHold),
            "t" => Ok(Outcome::TouchedOther),
            other => Err(format!("{other:?}: answer y, n, d, t or q")),
        })
    }

    fn count(&mut self, question: &str, default: Option<usize>) -> Result<Reply<usize>> {
        let q = match default {
            Some(d) => format!("{question} [{d}]:"),
            None => format!("{question}:"),
        };
        self.ask(&q, |a| {
            if a.is_empty() {
                return default.ok_or_else(|| "give a number (or q)".to_string());
            }
            a.parse::<usize>()
                .map_err(|_| format!("{a:?}: give a whole number (or q)"))
        })
    }

    fn object(&mut self, set: usize) -> Result<Reply<Option<NamedObject>>> {
        let q = format!(
            "set {set}: place one object alone on the table and name it (`name [fruit|box|column]`; \
             empty: end of the set; q: quit):"
        );
        self.ask(&q, |a| {
            let mut words = a.split_whitespace();
            let Some(name) = words.next() else {
                return Ok(None);
            };
            let category = words.next().map(str::to_lowercase);
            if words.next().is_some() {
                return Err(format!("{a:?}: give a name and at most a category"));
            }
            Ok(Some((name.to_string(), category)))
        })
    }

    fn confirm(&mut self, prompt: &str) -> Result<Reply<()>> {
        self.ask(&format!("{prompt} [Enter]"), |a| {
            if a.is_empty() {
                Ok(())
            } else {
                Err(format!("{a:?}: press Enter when done (or q)"))
            }
        })
    }
}

/// Settings of an operator-judged trial.
#[derive(Clone, Debug)]
pub struct OperatorConfig {
    /// Clutter (objects piled, attempts until cleared or the limit) or single target.
    pub clutter: bool,
    /// Rounds (clutter) or sets (single).
    pub rounds: usize,
    /// Attempt limit per clutter round, or attempts per object per set (single).
    pub attempts: usize,
    /// Execution parameters.
    pub exec: ExecConfig,
    /// Where the gripper opens after an attempt: a tcp position (world, m) reached with the hand
    /// pointing down; `None`: at the home pose.
    pub drop_position: Option<[f32; 3]>,
    /// A close that ends narrower than this (m) is shown to the operator as a likely miss.
    pub missed_width: f32,
    /// Timeout of the moves home and to the drop pose (s).
    pub move_timeout: f64,
    /// Seed (recorded in the results; the planner has its own).
    pub seed: u64,
}

impl Default for OperatorConfig {
    fn default() -> Self {
        OperatorConfig {
            clutter: true,
            rounds: 1,
            attempts: 10,
            exec: ExecConfig::default(),
            drop_position: None,
            missed_width: 0.002,
            move_timeout: 15.0,
            seed: 0,
        }
    }
}

/// Why an operator trial ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Ended {
    /// All rounds or sets were done.
    Done,
    /// The operator quit.
    Quit,
}

/// An operator trial's results and how it ended.
#[derive(Clone, Debug)]
pub struct OperatorRun {
    /// SR / CR / PT and every attempt, as in the simulated experiments.
    pub results: Results,
    /// Done or quit.
    pub ended: Ended,
}

/// What one attempt came to.
enum Step {
    /// Recorded with its preparation time; `quit`: the operator then ended the run.
    Recorded {
        verdict: Verdict,
        pt_s: f64,
        quit: bool,
    },
    /// The operator quit before judging it (not recorded).
    Quit,
}

impl Step {
    fn done(verdict: Verdict, pt_s: f64) -> Step {
        Step::Recorded {
            verdict,
            pt_s,
            quit: false,
        }
    }
}

/// Moves to the model's home (view) pose in checked joint steps.
fn go_home<R: Robot>(robot: &mut Safe<R>, cfg: &OperatorConfig) -> Result<()> {
    let home = robot.model().home();
    move_joints_in_steps(robot, &home, cfg.move_timeout)
        .map_err(|e| Error::Hardware(format!("moving to the home pose: {e}")))
}

/// Opens the gripper over the drop pose (or at home), then goes home.
fn release<R: Robot>(
    robot: &mut Safe<R>,
    gripper: &GripperGeometry,
    cfg: &OperatorConfig,
) -> Result<()> {
    match cfg.drop_position {
        Some(p) => {
            let model: RobotModel = robot.model().clone();
            let mut last = None;
            for y in [Vec3::y(), -Vec3::y(), Vec3::x(), -Vec3::x()] {
                let t = Iso3::from_parts(p.into(), frame_from_xy(&-Vec3::z(), &y));
                match robot.move_pose(&t, cfg.move_timeout) {
                    Ok(()) => {
                        last = None;
                        break;
                    }
                    Err(Error::Limit { .. }) => {
                        match move_in_steps(robot, &model, &t, cfg.move_timeout) {
                            Ok(()) => {
                                last = None;
                                break;
                            }
                            Err(e) => last = Some(e),
                        }
                    }
                    Err(e) => last = Some(e),
                }
            }
            match last {
                None => {}
                Some(e @ (Error::Unreachable(_) | Error::Limit { .. })) => {
                    return Err(Error::invalid(
                        "drop pose",
                        format!("({}, {}, {}) m, hand pointing down: {e}", p[0], p[1], p[2]),
                    ))
                }
                Some(e) => {
                    return Err(Error::Hardware(format!(
                        "moving to the drop pose ({}, {}, {}) m: {e}",
                        p[0], p[1], p[2]
                    )))
                }
            }
        }
        None => go_home(robot, cfg)?,
    }
    robot.open_gripper(gripper.max_opening)?;
    robot.wait(0.5)?;
    go_home(robot, cfg)
}

/// One attempt: home, capture, plan, execute, verdict (asked or automatic), release.
fn attempt<R: Robot>(
    robot: &mut Safe<R>,
    planner: &mut dyn GraspPlanner,
    gripper: &GripperGeometry,
    cfg: &OperatorConfig,
    operator: &mut dyn Operator,
    name: &str,
) -> Result<Step> {
    go_home(robot, cfg)?;
    robot.open_gripper(gripper.max_opening)?;
    robot.wait(0.1)?;
    let frame = robot.capture()?;
    let q = if frame.joints.is_empty() {
        robot.joint_state()?.positions
    } else {
        frame.joints.clone()
    };
    let model = robot.model().clone();
    let plan = planner.plan(&frame, &model, &q)?;
    let pt = plan.pt_s;
    let auto = |failure: Failure, closed_width: Option<f32>, detail: String| Verdict {
        success: false,
        failure: Some(failure),
        target: None,
        touched_others: vec![],
        closed_width,
        detail,
    };
    let Some(best) = plan.best() else {
        operator.say(&format!(
            "{name}: no feasible grasp among {} candidates (✗), recorded as a failure",
            plan.ranked.len()
        ))?;
        return Ok(Step::done(auto(Failure::NoGrasp, None, String::new()), pt));
    };
    let g = Grasp {
        pose: best.pose,
        width: best.width,
    };
    let p = g.pose.translation.vector;
    operator.say(&format!(
        "{name}: grasp rank {} (score {:.3}, width {:.1} mm) at ({:.3}, {:.3}, {:.3}), PT {:.2} s",
        best.rank,
        best.score,
        g.width * 1e3,
        p.x,
        p.y,
        p.z,
        pt
    ))?;
    let mut closed: Option<f32> = None;
    // The executor's first move is a straight line from where the hand is to the waypoint above
    // the pre-grasp pose; from the home pose that line can turn the wrist by more than a safety
    // layer's largest joint step, so the arm first goes there in checked joint waypoints.
    let pre = gripper.retreat(&g.pose, cfg.exec.pregrasp);
    let start = waypoint(&g.pose, &pre, cfg.exec.approach_height).unwrap_or(pre);
    let result = move_in_steps(robot, &model, &start, cfg.exec.timeout).and_then(|()| {
        execute(robot, &g, gripper, &cfg.exec, &mut |phase, r| {
            if phase == Phase::Closed {
                closed = Some(r.gripper_width()?);
            }
            Ok(())
        })
    });
    let verdict = match result {
        Ok(width) => {
            let mut hints = vec![];
            if width < cfg.missed_width {
                hints.push(format!(
                    "the gripper closed to {:.1} mm: probably nothing in it (missed)",
                    width * 1e3
                ));
            }
            match operator.judge(name, &hints)? {
                Reply::Quit => {
                    release(robot, gripper, cfg)?;
                    return Ok(Step::Quit);
                }
                Reply::Answer(o) => {
                    let mut detail = format!("operator: {o:?}");
                    for h in &hints {
                        detail += &format!("; {h}");
                    }
                    Verdict {
                        success: o == Outcome::Success,
                        failure: o.failure(),
                        target: None,
                        touched_others: vec![],
                        closed_width: Some(width),
                        detail,
                    }
                }
            }
        }
        Err(e) => {
            let stop = robot.stop();
            let failure = match &e {
                Error::Limit { .. } => Failure::Refused,
                Error::Unreachable(_) => Failure::Unreachable,
                _ => Failure::MotionError,
            };
            let mut detail = e.to_string();
            if let Err(s) = stop {
                detail += &format!("; stop: {s}");
            }
            operator.say(&format!(
                "{name}: {detail}; the arm was stopped; recorded as a failure ({})",
                failure_name(failure)
            ))?;
            if let Some(why) = robot.stopped().map(str::to_string) {
                let prompt = format!(
                    "the safety layer stopped ({why}): check the arm and the scene, then press \
                     Enter to reset it and go on, or q to quit"
                );
                match operator.confirm(&prompt)? {
                    Reply::Answer(()) => robot.reset(),
                    Reply::Quit => {
                        return Ok(Step::Recorded {
                            verdict: auto(failure, closed, detail),
                            pt_s: pt,
                            quit: true,
                        })
                    }
                }
            }
            auto(failure, closed, detail)
        }
    };
    if !verdict.success {
        planner.grasp_failed(&g.pose);
    }
    release(robot, gripper, cfg)?;
    Ok(Step::done(verdict, pt))
}

fn failure_name(f: Failure) -> String {
    serde_json::to_value(f)
        .ok()
        .and_then(|v| v.as_str().map(String::from))
        .unwrap_or_default()
}

/// Writes `results.json` and `results.md` into `dir` (atomically).
pub fn write_results(dir: &Path, results: &Results) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let json = serde_json::to_string_pretty(results)
        .map_err(|e| Error::invalid("results", e.to_string()))?;
    crate::error::write_atomic(&dir.join("results.json"), json.as_bytes())?;
    crate::error::write_atomic(
        &dir.join("results.md"),
        results_markdown(results).as_bytes(),
    )
}

/// Runs an operator-judged trial on `robot` (behind the safety layer; its model plans and moves)
/// with `planner`; answers come from `operator`. With `out`, `results.json` / `results.md` are
/// rewritten there after every attempt, so a quit or an error keeps what was done. Clutter: at
/// each round's start the operator says how many objects are on the table and at its end how
/// many are left (CR = removed / placed); a round ends after `attempts` attempts, as many
/// successes as objects, or a ✗. The planner hears of each failed grasp and of each new
/// scene (a round; in single mode, a placement). Single: per set, the operator names each object placed and puts it
/// back in a new pose before every further attempt. Errors (a move home or to the drop pose
/// refused, the camera failing) end the run after the results so far are written.
pub fn run_operator_trial<R: Robot>(
    robot: &mut Safe<R>,
    planner: &mut dyn GraspPlanner,
    gripper: &GripperGeometry,
    cfg: &OperatorConfig,
    operator: &mut dyn Operator,
    out: Option<&Path>,
) -> Result<OperatorRun> {
    let mut log: Vec<Attempt> = vec![];
    let (mut placed_total, mut removed_total) = (0usize, 0usize);
    let planner_name = planner.name();
    let mode = if cfg.clutter { "clutter" } else { "single" };
    let exp = ExperimentConfig {
        seed: cfg.seed,
        ..Default::default()
    };
    let cr = |placed: usize, removed: usize| {
        (cfg.clutter && placed > 0).then(|| removed as f64 / placed as f64)
    };
    let save = |log: &[Attempt], placed: usize, removed: usize| -> Result<Results> {
        let r = summarise(mode, &planner_name, &exp, log.to_vec(), cr(placed, removed));
        if let Some(dir) = out {
            write_results(dir, &r)?;
        }
        Ok(r)
    };
    let mut ended = Ended::Done;
    let result = (|| -> Result<()> {
        'rounds: for round in 0..cfg.rounds {
            if cfg.clutter {
                let q = format!("round {round}: arrange the objects; how many are on the table?");
                let placed = match operator.count(&q, None)? {
                    Reply::Answer(n) => n,
                    Reply::Quit => {
                        ended = Ended::Quit;
                        break 'rounds;
                    }
                };
                placed_total += placed;
                planner.new_scene();
                let mut successes = 0usize;
                let mut quit = false;
                for k in 0..cfg.attempts {
                    if successes >= placed {
                        break;
                    }
                    let name = format!("round {round} attempt {k}");
                    match attempt(robot, planner, gripper, cfg, operator, &name)? {
                        Step::Quit => {
                            quit = true;
                            break;
                        }
                        Step::Recorded {
                            verdict,
                            pt_s,
                            quit: q,
                        } => {
                            successes += verdict.success as usize;
                            // A ✗ ends the round, as in simulation: the scene has not changed,
                            // so planning it again gives the same answer.
                            let no_grasp = verdict.failure == Some(Failure::NoGrasp);
                            log.push(Attempt {
                                round,
                                index: k,
                                object: None,
                                category: None,
                                verdict,
                                pt_s,
                            });
                            save(&log, placed_total, removed_total + successes)?;
                            if q {
                                quit = true;
                                break;
                            }
                            if no_grasp {
                                operator.say(&format!(
                                    "round {round}: no feasible grasp (✗), the round ends"
                                ))?;
                                break;
                            }
                        }
                    }
                }
                if quit {
                    // The round was cut short: what the successes removed.
                    removed_total += successes.min(placed);
                    ended = Ended::Quit;
                    break 'rounds;
                }
                let q = format!("round {round} ended: how many objects are left on the table?");
                match operator.count(&q, Some(placed.saturating_sub(successes)))? {
                    Reply::Answer(left) => removed_total += placed.saturating_sub(left),
                    Reply::Quit => {
                        removed_total += successes.min(placed);
                        ended = Ended::Quit;
                        break 'rounds;
                    }
                }
                save(&log, placed_total, removed_total)?;
            } else {
                let mut index = 0usize;
                loop {
                    let (object, category) = match operator.object(round)? {
                        Reply::Quit => {
                            ended = Ended::Quit;
                            break 'rounds;
                        }
                        Reply::Answer(None) => break,
                        Reply::Answer(Some(o)) => o,
                    };
                    for k in 0..cfg.attempts {
                        if k > 0 {
                            let p = format!("put the {object} back alone in a new pose");
                            if operator.confirm(&p)? == Reply::Quit {
                                ended = Ended::Quit;
                                break 'rounds;
                            }
                        }
                        // The object was put back in a new pose: a new scene.
                        planner.new_scene();
                        let name = format!("set {round} {object} attempt {k}");
                        match attempt(robot, planner, gripper, cfg, operator, &name)? {
                            Step::Quit => {
                                ended = Ended::Quit;
                                break 'rounds;
                            }
                            Step::Recorded {
                                verdict,
                                pt_s,
                                quit,
                            } => {
                                log.push(Attempt {
                                    round,
                                    index,
                                    object: Some(object.clone()),
                                    category: category.clone(),
                                    verdict,
                                    pt_s,
                                });
                                index += 1;
                                save(&log, 0, 0)?;
                                if quit {
                                    ended = Ended::Quit;
                                    break 'rounds;
                                }
                            }
                        }
                    }
                }
            }
        }
        Ok(())
    })();
    // Whatever happened, the results so far are written.
    let results = save(&log, placed_total, removed_total)?;
    if let Err(e) = result {
        let _ = robot.stop();
        return Err(e);
    }
    Ok(OperatorRun { results, ended })
}
