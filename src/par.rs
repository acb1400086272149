//! A map over items on several threads, the items claimed a few at a time, the results in the
//! items' order (so they do not depend on the thread count).

use std::sync::atomic::{AtomicUsize, Ordering};

/// The available cores.
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// `f` of each item on up to `threads` threads (the calling one among them), `claim` items
/// taken at a time: a thread the OS sets aside (another process busy on the cores) then holds
/// up only the items it has claimed.
pub fn map<T: Sync, R: Send>(
    items: &[T],
    threads: usize,
    claim: usize,
    f: impl Fn(&T) -> R + Sync,
) -> Vec<R> {
    let claim = claim.max(1);
    let threads = threads.min(items.len().div_ceil(claim)).max(1);
    if threads == 1 {
        return items.iter().map(f).collect();
    }
    let next = AtomicUsize::new(0);
    let work = || {
        let mut done: Vec<(usize, R)> = Vec::new();
        loop {
            let k = next.fetch_add(claim, Ordering::Relaxed);
            if k >= items.len() {
                return done;
            }
            done.extend(
                items
                    .iter()
                    .enumerate()
                    .skip(k)
                    .take(claim)
                    .map(|(i, t)| (i, f(t))),
            );
        }
    };
    let mut done = std::thread::scope(|s| {
        let rest: Vec<_> = (1..threads).map(|_| s.spawn(work)).collect();
        let mut done = work();
        for h in rest {
            done.extend(h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)));
        }
        done
    });
    done.sort_unstable_by_key(|d| d.0);
    done.into_iter().map(|d| d.1).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_results_are_in_item_order_on_any_thread_count() {
        let items: Vec<u64> = (0..1000).collect();
        let want: Vec<u64> = items.iter().map(|i| i * i).collect();
        for threads in [1, 2, 3, 8] {
            for claim in [1, 4, 7, 2000] {
                assert_eq!(
                    map(&items, threads, claim, |i| i * i),
                    want,
                    "{threads} threads, claim {claim}"
                );
            }
        }
        assert!(map(&[] as &[u64], 4, 4, |i| *i).is_empty());
    }
}
