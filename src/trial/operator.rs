//! Grasp trials on a cell without simulator truth (a real arm): the operator is the judge.
//! Each attempt moves the arm to its home (view) pose, captures one frame, plans, executes the
//! chosen grasp through the [`Robot`] trait behind the safety layer, asks the operator for the
//! verdict, then opens the gripper over a drop pose and goes home again. Refusals of the safety
//! layer, unreachable poses and motion errors are recorded as failures (with their message)
//! without a question, the arm stopped; the questions come from an [`Operator`] ([`Console`]
//! reads them from any `BufRead`, so tests script the answers). Results are the same
//! `results.json` / `results.md` as the simulated experiments, rewritten after every attempt.

use crate::error::{Error, Result};
use crate::hardware::moves::{go_home, move_in_steps};
use crate::hardware::safety::Safe;
use crate::hardware::Robot;
use crate::math::iso_to_rows;
use crate::math::{frame_from_xy, Iso3, Vec3};
use crate::plan::GraspPlanner;
use crate::robot::RobotModel;
use crate::robot::{Approach, GripperGeometry};
use crate::trial::executor::{execute, ExecConfig, Grasp, Phase};
use crate::trial::judge::{Failure, Verdict};
use crate::trial::protocol::{
    run_trial, Judged, Mode, Protocol, TrialCell, TrialOutcome, TrialRun,
};
pub use crate::trial::protocol::{Ended, NamedObject, Reply};
use crate::trial::results::ChosenGrasp;
use std::io::{BufRead, Write};
use std::path::Path;

/// An operator trial's results and how it ended.
pub type OperatorRun = TrialOutcome;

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
    /// The path to and from each grasp (the planner's checks follow the same).
    pub approach: Approach,
    /// Where the gripper opens after an attempt: a tcp position (world, m) reached with the hand
    /// pointing down; `None`: at the home pose.
    pub drop_position: Option<[f32; 3]>,
    /// A close that ends narrower than this (m) is shown to the operator as a likely miss.
    pub missed_width: f32,
    /// Timeout of the moves home and to the drop pose (s).
    pub move_timeout: f64,
    /// Seed (recorded in the results; the planner has its own).
    pub seed: u64,
    /// What the run was started with (scene, model, robot file), recorded in `results.json`.
    pub invocation: serde_json::Value,
    /// The resolved settings, recorded in `results.json`.
    pub settings: serde_json::Value,
}

impl Default for OperatorConfig {
    fn default() -> Self {
        OperatorConfig {
            clutter: true,
            rounds: 1,
            attempts: 10,
            exec: ExecConfig::default(),
            approach: Approach::default(),
            drop_position: None,
            missed_width: 0.002,
            move_timeout: 15.0,
            seed: 0,
            invocation: serde_json::Value::Null,
            settings: serde_json::Value::Null,
        }
    }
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
        None => go_home(robot, cfg.move_timeout)?,
    }
    robot.open_gripper(gripper.max_opening)?;
    robot.wait(0.5)?;
    go_home(robot, cfg.move_timeout)
}

/// A real cell as a [`TrialCell`]: the arm behind the safety layer, the operator placing,
/// judging and counting.
pub struct OperatorCell<'a, R: Robot> {
    robot: &'a mut Safe<R>,
    gripper: GripperGeometry,
    cfg: &'a OperatorConfig,
    operator: &'a mut dyn Operator,
    clutter: bool,
    placed: usize,
    /// The single-target object the operator named last.
    object: String,
}

impl<'a, R: Robot> OperatorCell<'a, R> {
    /// The cell of `robot` (its model plans and moves) with `gripper`, asking `operator`.
    pub fn new(
        robot: &'a mut Safe<R>,
        gripper: &GripperGeometry,
        cfg: &'a OperatorConfig,
        operator: &'a mut dyn Operator,
    ) -> Self {
        OperatorCell {
            robot,
            gripper: *gripper,
            cfg,
            operator,
            clutter: cfg.clutter,
            placed: 0,
            object: String::new(),
        }
    }

    /// One attempt: home, capture, plan, execute, verdict (asked or automatic), release.
    fn run_attempt(
        &mut self,
        planner: &mut dyn GraspPlanner,
        name: &str,
    ) -> Result<Option<Judged>> {
        let (robot, gripper, cfg) = (&mut *self.robot, &self.gripper, self.cfg);
        let operator = &mut *self.operator;
        go_home(robot, cfg.move_timeout)?;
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
            weak: None,
        };
        let judged = |verdict: Verdict, grasp: Option<ChosenGrasp>, quit: bool| Judged {
            verdict,
            pt_s: pt,
            view_clear: false,
            object: None,
            grasp,
            scene_seed: None,
            target_pose: None,
            quit,
        };
        if plan.points.is_empty() && self.clutter {
            operator.say(&format!(
                "{name}: nothing above the table in view: the round ends"
            ))?;
            return Ok(Some(Judged {
                view_clear: true,
                ..judged(auto(Failure::NoGrasp, None, String::new()), None, false)
            }));
        }
        let Some(best) = plan.best() else {
            operator.say(&format!(
                "{name}: no feasible grasp among {} candidates (✗), recorded as a failure",
                plan.ranked.len()
            ))?;
            return Ok(Some(judged(
                auto(Failure::NoGrasp, None, String::new()),
                None,
                false,
            )));
        };
        let g = Grasp {
            pose: best.pose,
            width: best.width,
        };
        let chosen = ChosenGrasp {
            pose: iso_to_rows(&best.pose),
            width: best.width,
            score: best.score,
            rank: best.rank,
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
        let result = execute(
            robot,
            &model,
            &g,
            gripper,
            &cfg.exec,
            &cfg.approach,
            &mut |phase, r| {
                if phase == Phase::Closed {
                    closed = Some(r.gripper_width()?);
                }
                Ok(())
            },
        );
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
                        return Ok(None);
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
                            weak: None,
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
                            return Ok(Some(judged(
                                auto(failure, closed, detail),
                                Some(chosen),
                                true,
                            )))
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
        Ok(Some(judged(verdict, Some(chosen), false)))
    }
}

impl<R: Robot> TrialCell for OperatorCell<'_, R> {
    fn single_object(&mut self, set: usize, _index: usize) -> Result<Reply<Option<NamedObject>>> {
        let r = self.operator.object(set)?;
        if let Reply::Answer(Some((name, _))) = &r {
            self.object = name.clone();
        }
        Ok(r)
    }

    fn place_single(
        &mut self,
        _set: usize,
        _index: usize,
        k: usize,
        _step: usize,
    ) -> Result<Reply<bool>> {
        // The first placement is the one the operator named; later ones are put back.
        if k == 0 {
            return Ok(Reply::Answer(true));
        }
        let p = format!("put the {} back alone in a new pose", self.object);
        Ok(match self.operator.confirm(&p)? {
            Reply::Quit => Reply::Quit,
            Reply::Answer(()) => Reply::Answer(true),
        })
    }

    fn place_clutter(&mut self, round: usize, _step: usize) -> Result<Reply<usize>> {
        let q = format!("round {round}: arrange the objects; how many are on the table?");
        let r = self.operator.count(&q, None)?;
        if let Reply::Answer(n) = r {
            self.placed = n;
        }
        Ok(r)
    }

    fn cleared(&mut self, successes: usize) -> bool {
        successes >= self.placed
    }

    fn attempt(
        &mut self,
        planner: &mut dyn GraspPlanner,
        _step: usize,
        name: &str,
    ) -> Result<Option<Judged>> {
        self.run_attempt(planner, name)
    }

    fn removed(&mut self, round: usize, successes: usize) -> Result<Reply<usize>> {
        let q = format!("round {round} ended: how many objects are left on the table?");
        let placed = self.placed;
        Ok(
            match self
                .operator
                .count(&q, Some(placed.saturating_sub(successes)))?
            {
                Reply::Answer(left) => Reply::Answer(placed.saturating_sub(left)),
                Reply::Quit => Reply::Quit,
            },
        )
    }

    fn say(&mut self, msg: &str) -> Result<()> {
        self.operator.say(msg)
    }
}

fn failure_name(f: Failure) -> String {
    serde_json::to_value(f)
        .ok()
        .and_then(|v| v.as_str().map(String::from))
        .unwrap_or_default()
}

/// Runs an operator-judged trial on `robot` (behind the safety layer; its model plans and moves)
/// with `planner`; answers come from `operator`. With `out`, `results.json` / `results.md` are
/// rewritten there after every attempt, so a quit or an error keeps what was done. Clutter: at
/// each round's start the operator says how many objects are on the table and at its end how
/// many are left (CR = removed / placed). Single: per set, the operator names each object
/// placed and puts it back in a new pose before every further attempt. Errors (a move home or
/// to the drop pose refused, the camera failing) end the run after the results so far are
/// written, the arm stopped.
pub fn run_operator_trial<R: Robot>(
    robot: &mut Safe<R>,
    planner: &mut dyn GraspPlanner,
    gripper: &GripperGeometry,
    cfg: &OperatorConfig,
    operator: &mut dyn Operator,
    out: Option<&Path>,
) -> Result<TrialOutcome> {
    let run = TrialRun {
        mode: if cfg.clutter {
            Mode::Clutter
        } else {
            Mode::Single
        },
        rounds: cfg.rounds,
        seed: cfg.seed,
        protocol: Protocol {
            attempts_per_object: cfg.attempts,
            clutter_attempts: cfg.attempts,
            ..Protocol::default()
        },
        invocation: cfg.invocation.clone(),
        settings: cfg.settings.clone(),
    };
    let mut cell = OperatorCell::new(robot, gripper, cfg, operator);
    let r = run_trial(&mut cell, planner, &run, &mut |_| {}, out);
    if r.is_err() {
        let _ = cell.robot.stop();
    }
    r
}
