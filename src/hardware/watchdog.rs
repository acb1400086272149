//! A wall-clock watchdog for blocking robot calls: a helper thread watches the deadline of the
//! call in progress and, when it passes while the call is still running, runs a stop hook (an
//! adapter's way to abort a hung driver call). The caller learns of the overrun when the call
//! returns.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Called from the watchdog thread with the name of the overrunning call.
pub type StopHook = Arc<dyn Fn(&str) + Send + Sync>;

/// The longest limit the watchdog accepts, in seconds (one day).
const MAX_LIMIT_S: f64 = 86_400.0;

/// A call that took longer than its limit.
#[derive(Clone, Debug, PartialEq)]
pub struct Overrun {
    /// Name of the call.
    pub what: String,
    /// Its wall-clock limit in seconds.
    pub limit_s: f64,
    /// How long it took in seconds.
    pub elapsed_s: f64,
    /// Whether the deadline passed (and the stop hook ran) while the call was still running.
    pub fired_during_call: bool,
}

struct Armed {
    deadline: Instant,
    what: String,
}

#[derive(Default)]
struct State {
    armed: Option<Armed>,
    fired: bool,
    quit: bool,
    hook: Option<StopHook>,
}

#[derive(Default)]
struct Shared {
    state: Mutex<State>,
    cv: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// Watches one blocking call at a time (see the module docs); the thread starts on first use.
#[derive(Default)]
pub struct Watchdog {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for Watchdog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Watchdog")
            .field("running", &self.thread.is_some())
            .finish()
    }
}

impl Watchdog {
    /// A watchdog without a stop hook.
    pub fn new() -> Self {
        Self::default()
    }

    /// Sets the hook run (on the watchdog thread) when a call overruns its limit.
    pub fn set_stop_hook(&self, hook: StopHook) {
        self.shared.lock().hook = Some(hook);
    }

    /// Runs `f` under a wall-clock limit of `limit_s` seconds (clamped to 1 µs … one day);
    /// returns its result and, if it took longer, the overrun.
    pub fn run<T>(
        &mut self,
        what: &str,
        limit_s: f64,
        f: impl FnOnce() -> T,
    ) -> (T, Option<Overrun>) {
        let limit_s = if limit_s.is_finite() {
            limit_s.clamp(1e-6, MAX_LIMIT_S)
        } else {
            MAX_LIMIT_S
        };
        self.ensure_thread();
        let start = Instant::now();
        {
            let mut st = self.shared.lock();
            st.fired = false;
            st.armed = Some(Armed {
                deadline: start + Duration::from_secs_f64(limit_s),
                what: what.to_string(),
            });
        }
        self.shared.cv.notify_all();
        let out = f();
        let elapsed_s = start.elapsed().as_secs_f64();
        let fired = {
            let mut st = self.shared.lock();
            st.armed = None;
            std::mem::take(&mut st.fired)
        };
        let overrun = (fired || elapsed_s > limit_s).then(|| Overrun {
            what: what.to_string(),
            limit_s,
            elapsed_s,
            fired_during_call: fired,
        });
        (out, overrun)
    }

    fn ensure_thread(&mut self) {
        if self.thread.is_some() {
            return;
        }
        let shared = self.shared.clone();
        self.thread = Some(
            std::thread::Builder::new()
                .name("ssgrasp-watchdog".into())
                .spawn(move || watch(&shared))
                .expect("spawning the watchdog thread"),
        );
    }
}

/// The watchdog thread: sleeps until the armed deadline, then marks the call fired and runs the
/// hook (outside the lock).
fn watch(shared: &Shared) {
    let mut st = shared.lock();
    loop {
        if st.quit {
            return;
        }
        let Some(deadline) = st.armed.as_ref().map(|a| a.deadline) else {
            st = shared.cv.wait(st).unwrap_or_else(|e| e.into_inner());
            continue;
        };
        let now = Instant::now();
        if now < deadline {
            st = shared
                .cv
                .wait_timeout(st, deadline - now)
                .unwrap_or_else(|e| e.into_inner())
                .0;
            continue;
        }
        let what = st.armed.take().map(|a| a.what).unwrap_or_default();
        st.fired = true;
        let hook = st.hook.clone();
        drop(st);
        if let Some(h) = hook {
            h(&what);
        }
        st = shared.lock();
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.shared.lock().quit = true;
        self.shared.cv.notify_all();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn quick_calls_pass_and_slow_ones_fire_the_hook_while_running() {
        let mut w = Watchdog::new();
        let fired = Arc::new(AtomicUsize::new(0));
        let f2 = fired.clone();
        w.set_stop_hook(Arc::new(move |_| {
            f2.fetch_add(1, Ordering::SeqCst);
        }));
        for _ in 0..100 {
            let (v, o) = w.run("quick", 1.0, || 7);
            assert_eq!((v, o), (7, None));
        }
        let seen = fired.clone();
        let (during, o) = w.run("slow", 0.05, || {
            std::thread::sleep(Duration::from_millis(200));
            seen.load(Ordering::SeqCst)
        });
        let o = o.expect("overrun");
        assert_eq!(during, 1, "the hook ran while the call was still running");
        assert!(o.fired_during_call && o.elapsed_s >= 0.2 && o.what == "slow");
        let (_, o) = w.run("quick again", 1.0, || ());
        assert!(o.is_none());
        assert_eq!(fired.load(Ordering::SeqCst), 1);
    }
}
