//! The grasp protocols, each written once over a [`TrialCell`]: the paper's single target
//! (each object alone, several attempts per object and set) and clutter (a pile, attempts until
//! cleared, a limit, a ✗ or a clear view), and VGN's clutter removal (the same loop under
//! VGN's rules: no limit, a ✗ is not an attempt, two failures in a row end the round). The
//! simulated cell judges from physics, the operator console from the person at a real cell;
//! the loops here do not know which.

use crate::error::Result;
use crate::object::Split;
use crate::plan::GraspPlanner;
use crate::trial::judge::{Failure, Verdict};
use crate::trial::results::{summarise, write_results, Attempt, ChosenGrasp, Results};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Which protocol a trial runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Each object alone on the table.
    Single,
    /// A pile of objects, grasped one after another.
    Clutter,
    /// VGN's clutter-removal benchmark (Breyer et al.): rounds of `vgn_objects` objects.
    Vgn,
}

impl Mode {
    /// `single` or `clutter`.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Single => "single",
            Mode::Clutter => "clutter",
            Mode::Vgn => "vgn",
        }
    }

    /// Whether rounds of several objects are cleared (clutter, VGN).
    pub fn is_clutter(self) -> bool {
        self != Mode::Single
    }
}

/// The protocol's counts: attempts per object, objects and attempts per clutter round, which
/// objects (the paper: 4 attempts, 6 objects, 10 attempts, the unknown `test` objects).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Protocol {
    /// Attempts per object per set (single).
    pub attempts_per_object: usize,
    /// Objects per clutter round (simulation; on a real cell the operator places them).
    pub clutter_objects: usize,
    /// Attempt limit per clutter round.
    pub clutter_attempts: usize,
    /// Which library split the objects come from (simulation).
    pub split: Split,
    /// Objects per VGN round (VGN: 5).
    pub vgn_objects: usize,
    /// Failures in a row that end a VGN round (VGN: 2).
    pub vgn_failures_in_a_row: usize,
}

impl Default for Protocol {
    fn default() -> Self {
        Protocol {
            attempts_per_object: 4,
            clutter_objects: 6,
            clutter_attempts: 10,
            split: Split::Test,
            vgn_objects: 5,
            vgn_failures_in_a_row: 2,
        }
    }
}

/// One trial run: the protocol, how many rounds (clutter) or sets (single), the seed, and the
/// resolved settings recorded with the results.
#[derive(Clone, Debug)]
pub struct TrialRun {
    /// Single target or clutter.
    pub mode: Mode,
    /// Sets (single) or rounds (clutter).
    pub rounds: usize,
    /// Seed of the scenes (simulation) and of the results record.
    pub seed: u64,
    /// Attempts and objects.
    pub protocol: Protocol,
    /// What the run was started with beyond the settings (scene, model, robot file), written
    /// into `results.json`.
    pub invocation: serde_json::Value,
    /// Everything that decided the run, written into `results.json`.
    pub settings: serde_json::Value,
}

/// An answer, or the operator asking to end the run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Reply<T> {
    /// The answer.
    Answer(T),
    /// `q` (or the end of the input): end the run; the results so far are kept.
    Quit,
}

/// An object by name and, optionally, category (fruit, box, column).
pub type NamedObject = (String, Option<String>);

/// One attempt as the cell reports it.
#[derive(Clone, Debug)]
pub struct Judged {
    /// The verdict.
    pub verdict: Verdict,
    /// Preparation time, image to chosen grasp (s).
    pub pt_s: f64,
    /// The view held nothing above the table: not an attempt, and the clutter round ends.
    pub view_clear: bool,
    /// The object grasped (clutter, when the cell knows it), by name and category.
    pub object: Option<NamedObject>,
    /// The chosen grasp.
    pub grasp: Option<ChosenGrasp>,
    /// Seed of the scene (simulation).
    pub scene_seed: Option<u64>,
    /// The target's pose at planning time (simulation).
    pub target_pose: Option<[[f32; 4]; 4]>,
    /// The operator ended the run after this attempt (it is recorded).
    pub quit: bool,
}

/// What differs between a simulated and a real cell: setting up and re-arranging scenes,
/// judging an attempt, counting the objects removed.
pub trait TrialCell {
    /// The `index`-th object of single-target set `set`, or `None` when the set is done.
    fn single_object(&mut self, set: usize, index: usize) -> Result<Reply<Option<NamedObject>>>;
    /// Places that object alone for its attempt `k`; `false` when it did not stay on the
    /// table (not an attempt). `step` numbers the attempt in the run's log.
    fn place_single(
        &mut self,
        set: usize,
        index: usize,
        k: usize,
        step: usize,
    ) -> Result<Reply<bool>>;
    /// Sets up clutter round `round`; the number of objects placed.
    fn place_clutter(&mut self, round: usize, step: usize) -> Result<Reply<usize>>;
    /// Whether the table is clear after `successes` successful grasps this round.
    fn cleared(&mut self, successes: usize) -> bool;
    /// Plans on one view, executes the chosen grasp and judges it; `None` when the operator
    /// quit before judging (not recorded).
    fn attempt(
        &mut self,
        planner: &mut dyn GraspPlanner,
        step: usize,
        name: &str,
    ) -> Result<Option<Judged>>;
    /// How many objects this round's grasps removed, after `successes` successes.
    fn removed(&mut self, round: usize, successes: usize) -> Result<Reply<usize>>;
    /// Tells the person at the cell something (the simulated cell ignores it).
    fn say(&mut self, msg: &str) -> Result<()>;
}

/// How a trial ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Ended {
    /// All rounds or sets were done.
    Done,
    /// The operator quit.
    Quit,
}

/// A trial's results and how it ended.
#[derive(Clone, Debug)]
pub struct TrialOutcome {
    /// SR / CR / PT and every attempt.
    pub results: Results,
    /// Done or quit.
    pub ended: Ended,
}

/// The attempt log and the counts for CR, written after every attempt when there is a folder.
struct Book<'a> {
    run: &'a TrialRun,
    planner: String,
    log: Vec<Attempt>,
    round_ends: BTreeMap<String, usize>,
    placed: usize,
    removed: usize,
    /// What the current clutter round's successes removed so far (counted until its end).
    pending: usize,
    out: Option<&'a Path>,
}

impl Book<'_> {
    fn results(&self) -> Results {
        let cr = (self.run.mode.is_clutter() && self.placed > 0)
            .then(|| (self.removed + self.pending) as f64 / self.placed as f64);
        let mut r = summarise(
            self.run.mode.name(),
            &self.planner,
            self.run.seed,
            self.log.clone(),
            cr,
        );
        r.round_ends = self.round_ends.clone();
        r.run = self.run.invocation.clone();
        r.settings = self.run.settings.clone();
        r
    }

    fn save(&self) -> Result<()> {
        match self.out {
            Some(dir) => write_results(dir, &self.results()),
            None => Ok(()),
        }
    }

    fn record(&mut self, round: usize, index: usize, object: Option<NamedObject>, j: Judged) {
        let (object, category) = match object {
            Some((n, c)) => (Some(n), c),
            None => (None, None),
        };
        self.log.push(Attempt {
            round,
            index,
            object,
            category,
            verdict: j.verdict,
            pt_s: j.pt_s,
            scene_seed: j.scene_seed,
            grasp: j.grasp,
            target_pose: j.target_pose,
        });
    }
}

/// Runs the trial on `cell` with `planner`. `progress` hears of every recorded attempt; with
/// `out`, `results.json` / `results.md` are rewritten there after each one, so a quit or an
/// error keeps what was done. The planner hears of each failed grasp and of each new scene.
pub fn run_trial(
    cell: &mut dyn TrialCell,
    planner: &mut dyn GraspPlanner,
    run: &TrialRun,
    progress: &mut dyn FnMut(&Attempt),
    out: Option<&Path>,
) -> Result<TrialOutcome> {
    let mut book = Book {
        run,
        planner: planner.name(),
        log: vec![],
        round_ends: BTreeMap::new(),
        placed: 0,
        removed: 0,
        pending: 0,
        out,
    };
    let result = match run.mode {
        Mode::Single => single(cell, planner, &mut book, progress),
        Mode::Clutter => {
            let p = &run.protocol;
            let rules = Rules {
                attempt_limit: Some(p.clutter_attempts),
                no_grasp_is_attempt: true,
                failures_in_a_row: None,
            };
            clutter(cell, planner, &mut book, progress, rules)
        }
        Mode::Vgn => {
            let rules = Rules {
                attempt_limit: None,
                no_grasp_is_attempt: false,
                failures_in_a_row: Some(run.protocol.vgn_failures_in_a_row.max(1)),
            };
            clutter(cell, planner, &mut book, progress, rules)
        }
    };
    // Whatever happened, the results so far are written.
    book.save()?;
    let ended = result?;
    Ok(TrialOutcome {
        results: book.results(),
        ended,
    })
}

/// Single target: per set, each object alone, `attempts_per_object` placements of it.
fn single(
    cell: &mut dyn TrialCell,
    planner: &mut dyn GraspPlanner,
    book: &mut Book,
    progress: &mut dyn FnMut(&Attempt),
) -> Result<Ended> {
    let run = book.run;
    for set in 0..run.rounds {
        for index in 0.. {
            let object = match cell.single_object(set, index)? {
                Reply::Quit => return Ok(Ended::Quit),
                Reply::Answer(None) => break,
                Reply::Answer(Some(o)) => o,
            };
            for k in 0..run.protocol.attempts_per_object {
                match cell.place_single(set, index, k, book.log.len())? {
                    Reply::Quit => return Ok(Ended::Quit),
                    Reply::Answer(false) => continue, // fell off the table: not an attempt
                    Reply::Answer(true) => {}
                }
                // A new placement is a new scene.
                planner.new_scene();
                let name = format!("set {set} {} attempt {k}", object.0);
                let Some(j) = cell.attempt(planner, book.log.len(), &name)? else {
                    return Ok(Ended::Quit);
                };
                let quit = j.quit;
                book.record(set, k, Some(object.clone()), j);
                progress(book.log.last().expect("just recorded"));
                book.save()?;
                if quit {
                    return Ok(Ended::Quit);
                }
            }
        }
    }
    Ok(Ended::Done)
}

/// How a clutter round ends besides a clear table or a clear view.
#[derive(Clone, Copy, Debug)]
struct Rules {
    /// Attempts per round (the paper: 10; VGN: none).
    attempt_limit: Option<usize>,
    /// Whether a ✗ (no feasible grasp) is recorded as a failed attempt (the paper) or only
    /// ends the round (VGN).
    no_grasp_is_attempt: bool,
    /// Failures in a row that end the round (VGN: 2).
    failures_in_a_row: Option<usize>,
}

/// Clutter: per round a pile, attempts until it is cleared, the view holds nothing above the
/// table (not an attempt) or a ✗ (the scene has not changed, so planning it again gives the
/// same answer), and by `rules` an attempt limit or failures in a row. Objects left count
/// against CR.
fn clutter(
    cell: &mut dyn TrialCell,
    planner: &mut dyn GraspPlanner,
    book: &mut Book,
    progress: &mut dyn FnMut(&Attempt),
    rules: Rules,
) -> Result<Ended> {
    let run = book.run;
    for round in 0..run.rounds {
        let placed = match cell.place_clutter(round, book.log.len())? {
            Reply::Quit => return Ok(Ended::Quit),
            Reply::Answer(n) => n,
        };
        book.placed += placed;
        planner.new_scene();
        let mut successes = 0usize;
        let mut in_a_row = 0usize;
        let mut end = "attempt_limit";
        let mut quit = false;
        for k in 0.. {
            if cell.cleared(successes) {
                end = "cleared";
                break;
            }
            if rules.attempt_limit.is_some_and(|n| k >= n) {
                break;
            }
            let name = format!("round {round} attempt {k}");
            let Some(j) = cell.attempt(planner, book.log.len(), &name)? else {
                quit = true;
                break;
            };
            if j.view_clear {
                end = "view_clear";
                break;
            }
            let no_grasp = j.verdict.failure == Some(Failure::NoGrasp);
            quit = j.quit;
            if no_grasp && !rules.no_grasp_is_attempt {
                end = "no_grasp";
                break;
            }
            successes += j.verdict.success as usize;
            in_a_row = if j.verdict.success { 0 } else { in_a_row + 1 };
            let object = j.object.clone();
            book.record(round, k, object, j);
            progress(book.log.last().expect("just recorded"));
            book.pending = successes.min(placed);
            book.save()?;
            if quit {
                break;
            }
            if no_grasp {
                cell.say(&format!(
                    "round {round}: no feasible grasp (✗), the round ends"
                ))?;
                end = "no_grasp";
                break;
            }
            if rules.failures_in_a_row.is_some_and(|n| in_a_row >= n) {
                end = "failures_in_a_row";
                break;
            }
        }
        if quit {
            // The round was cut short: what the successes removed stays counted.
            return Ok(Ended::Quit);
        }
        if end == "attempt_limit" && cell.cleared(successes) {
            end = "cleared";
        }
        *book.round_ends.entry(end.to_string()).or_default() += 1;
        match cell.removed(round, successes)? {
            Reply::Answer(n) => {
                book.removed += n;
                book.pending = 0;
            }
            Reply::Quit => return Ok(Ended::Quit),
        }
        book.save()?;
    }
    Ok(Ended::Done)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::DepthFrame;
    use crate::plan::Plan;
    use crate::robot::RobotModel;

    /// Plans nothing: the scripted cell below never asks it.
    struct Unused;
    impl GraspPlanner for Unused {
        fn name(&self) -> String {
            "scripted".into()
        }
        fn plan(&mut self, _: &DepthFrame, _: &RobotModel, _: &[f32]) -> Result<Plan> {
            unreachable!("the scripted cell does not plan")
        }
    }

    /// A cell whose attempts follow a script per round: `s` success, `f` failure, `x` no
    /// grasp, `v` clear view; a round places 5 objects and each success removes one.
    struct Scripted {
        rounds: Vec<&'static str>,
        round: usize,
        at: usize,
        left: usize,
        removed: usize,
    }

    impl TrialCell for Scripted {
        fn single_object(&mut self, _: usize, _: usize) -> Result<Reply<Option<NamedObject>>> {
            unreachable!()
        }
        fn place_single(&mut self, _: usize, _: usize, _: usize, _: usize) -> Result<Reply<bool>> {
            unreachable!()
        }
        fn place_clutter(&mut self, round: usize, _: usize) -> Result<Reply<usize>> {
            (self.round, self.at, self.left, self.removed) = (round, 0, 5, 0);
            Ok(Reply::Answer(5))
        }
        fn cleared(&mut self, _: usize) -> bool {
            self.left == 0
        }
        fn attempt(
            &mut self,
            _: &mut dyn GraspPlanner,
            _: usize,
            _: &str,
        ) -> Result<Option<Judged>> {
            let c = self.rounds[self.round].as_bytes()[self.at];
            self.at += 1;
            let success = c == b's';
            if success {
                self.left -= 1;
                self.removed += 1;
            }
            let failure = match c {
                b's' => None,
                b'x' | b'v' => Some(Failure::NoGrasp),
                _ => Some(Failure::Slipped),
            };
            Ok(Some(Judged {
                verdict: Verdict {
                    success,
                    failure,
                    target: None,
                    touched_others: vec![],
                    closed_width: None,
                    detail: String::new(),
                    weak: Some(success || c == b'f'),
                },
                pt_s: 0.1,
                view_clear: c == b'v',
                object: None,
                grasp: None,
                scene_seed: None,
                target_pose: None,
                quit: false,
            }))
        }
        fn removed(&mut self, _: usize, _: usize) -> Result<Reply<usize>> {
            Ok(Reply::Answer(self.removed))
        }
        fn say(&mut self, _: &str) -> Result<()> {
            Ok(())
        }
    }

    fn run(mode: Mode, rounds: Vec<&'static str>) -> Results {
        let n = rounds.len();
        let mut cell = Scripted {
            rounds,
            round: 0,
            at: 0,
            left: 0,
            removed: 0,
        };
        let run = TrialRun {
            mode,
            rounds: n,
            seed: 1,
            protocol: Protocol::default(),
            invocation: serde_json::Value::Null,
            settings: serde_json::Value::Null,
        };
        run_trial(&mut cell, &mut Unused, &run, &mut |_| {}, None)
            .unwrap()
            .results
    }

    #[test]
    fn vgn_rounds_end_at_two_failures_in_a_row_and_a_no_grasp_is_not_an_attempt() {
        // Round 0: s f s f f → two in a row end it (5 attempts, 2 removed).
        // Round 1: s s s s s → cleared. Round 2: f s x → the ✗ ends it, not recorded.
        // Round 3: v → the clear view ends it before any attempt.
        let r = run(Mode::Vgn, vec!["sfsff", "sssss", "fsx", "v"]);
        assert_eq!((r.attempts, r.successes), (5 + 5 + 2, 2 + 5 + 1));
        assert_eq!(r.round_ends.get("failures_in_a_row"), Some(&1));
        assert_eq!(r.round_ends.get("cleared"), Some(&1));
        assert_eq!(r.round_ends.get("no_grasp"), Some(&1));
        assert_eq!(r.round_ends.get("view_clear"), Some(&1));
        assert!(!r.failures.contains_key("no_grasp"), "{:?}", r.failures);
        // DR: 8 removed of 20 placed; VGN's test passes the successes and the plain failures.
        assert!((r.cr.unwrap() - 8.0 / 20.0).abs() < 1e-12);
        assert!((r.weak_sr.unwrap() - 12.0 / 12.0).abs() < 1e-12);
        assert_eq!(r.mode, "vgn");
    }

    #[test]
    fn the_papers_clutter_counts_a_no_grasp_and_goes_on_after_failures() {
        // Failures in a row do not end a paper round; the ✗ is a recorded failed attempt.
        let r = run(Mode::Clutter, vec!["ffsx"]);
        assert_eq!((r.attempts, r.successes), (4, 1));
        assert_eq!(r.failures.get("no_grasp"), Some(&1));
        assert_eq!(r.round_ends.get("no_grasp"), Some(&1));
    }
}
