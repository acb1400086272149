//! The paper's two grasp protocols, each written once over a [`TrialCell`]: single target
//! (each object alone, several attempts per object and set) and clutter (a pile, attempts until
//! cleared, a limit, a ✗ or a clear view). The simulated cell judges from physics, the operator
//! console from the person at a real cell; the loops here do not know which.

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
}

impl Mode {
    /// `single` or `clutter`.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Single => "single",
            Mode::Clutter => "clutter",
        }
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
}

impl Default for Protocol {
    fn default() -> Self {
        Protocol {
            attempts_per_object: 4,
            clutter_objects: 6,
            clutter_attempts: 10,
            split: Split::Test,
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
        let cr = (self.run.mode == Mode::Clutter && self.placed > 0)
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
        Mode::Clutter => clutter(cell, planner, &mut book, progress),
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

/// Clutter: per round a pile, up to `clutter_attempts` attempts; a round ends when cleared, at
/// the limit, at a ✗ (counted as a failed attempt: the scene has not changed, so planning it
/// again gives the same answer) or when the view holds nothing above the table (not an
/// attempt). Objects left count against CR.
fn clutter(
    cell: &mut dyn TrialCell,
    planner: &mut dyn GraspPlanner,
    book: &mut Book,
    progress: &mut dyn FnMut(&Attempt),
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
        let mut end = "attempt_limit";
        let mut quit = false;
        for k in 0..run.protocol.clutter_attempts {
            if cell.cleared(successes) {
                end = "cleared";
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
            successes += j.verdict.success as usize;
            let no_grasp = j.verdict.failure == Some(Failure::NoGrasp);
            quit = j.quit;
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
