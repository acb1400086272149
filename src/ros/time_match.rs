//! Time matching: message stamps, series sorted by stamp, and a time matched to the samples
//! around it (the nearest within a tolerance, or interpolated between two within it).

use super::bag::MatchMode;
use crate::robot::ArmQ;

/// One decoded message with its time.
pub(super) struct Stamped<T> {
    /// Stamp, nanoseconds.
    pub(super) t_ns: i64,
    /// The message.
    pub(super) msg: T,
}

/// Stamp of a message: the header's, or the log time when the header's is zero.
pub(super) fn stamp(header_ns: i64, log_time: u64) -> i64 {
    if header_ns != 0 {
        header_ns
    } else {
        log_time as i64
    }
}

/// Nanoseconds as seconds.
pub(super) fn secs(ns: i64) -> f64 {
    ns as f64 * 1e-9
}

/// Sorts a series by stamp; returns how many stamps went back in time in the given order.
pub(super) fn sort_stamped<T>(v: &mut [Stamped<T>]) -> usize {
    let mut latest = i64::MIN;
    let mut back = 0;
    for s in v.iter() {
        if s.t_ns < latest {
            back += 1;
        }
        latest = latest.max(s.t_ns);
    }
    v.sort_by_key(|s| s.t_ns);
    back
}

/// The states bracketing time `t` in a sorted series: (index before or at, index after or at).
pub(super) fn bracket<T>(v: &[Stamped<T>], t: i64) -> (Option<usize>, Option<usize>) {
    let i = v.partition_point(|s| s.t_ns <= t);
    let before = i.checked_sub(1);
    let after = if before.is_some_and(|b| v[b].t_ns == t) {
        before
    } else {
        (i < v.len()).then_some(i)
    };
    (before, after)
}

/// How a time was matched in a series.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Matched {
    /// The sample at this index.
    Nearest(usize),
    /// Between the samples at these indices, with the weight of the second.
    Between(usize, usize, f64),
}

/// Matches time `t` in a sorted series, or says how far the nearest sample is (milliseconds;
/// `None` for an empty series).
pub(super) fn match_time<T>(
    v: &[Stamped<T>],
    t: i64,
    tol_ns: i64,
    mode: MatchMode,
) -> Result<Matched, Option<f64>> {
    let (b, a) = bracket(v, t);
    let gap = |i: Option<usize>| i.map(|i| (v[i].t_ns - t).abs());
    let (gb, ga) = (gap(b), gap(a));
    if let (Some(b), Some(a), Some(gb), Some(ga)) = (b, a, gb, ga) {
        if mode == MatchMode::Interpolate && gb <= tol_ns && ga <= tol_ns && a != b {
            let w = (t - v[b].t_ns) as f64 / (v[a].t_ns - v[b].t_ns) as f64;
            return Ok(Matched::Between(b, a, w));
        }
    }
    let nearest = match (b.zip(gb), a.zip(ga)) {
        (Some(x), Some(y)) => Some(if y.1 < x.1 { y } else { x }),
        (x, y) => x.or(y),
    };
    match nearest {
        Some((i, g)) if g <= tol_ns => Ok(Matched::Nearest(i)),
        Some((_, g)) => Err(Some(g as f64 * 1e-6)),
        None => Err(None),
    }
}

/// Joint positions at a match in a series of joint states (linear in time between two).
pub(super) fn joints_at(states: &[Stamped<ArmQ>], m: Matched) -> ArmQ {
    match m {
        Matched::Nearest(i) => states[i].msg,
        Matched::Between(a, b, w) => ArmQ::from_fn(states[a].msg.len(), |k| {
            let (qa, qb) = (states[a].msg[k] as f64, states[b].msg[k] as f64);
            (qa + (qb - qa) * w) as f32
        }),
    }
}

/// Joint positions at time `t` and how they were matched, or how far the nearest state is
/// (as [`match_time`]).
pub(super) fn match_joints(
    states: &[Stamped<ArmQ>],
    t: i64,
    tol_ns: i64,
    mode: MatchMode,
) -> Result<(ArmQ, Matched), Option<f64>> {
    match_time(states, t, tol_ns, mode).map(|m| (joints_at(states, m), m))
}

/// Stamp of the sample nearest time `t` minus `t`, milliseconds (`None` for an empty series).
pub(super) fn nearest_offset_ms<T>(v: &[Stamped<T>], t: i64) -> Option<f64> {
    let (b, a) = bracket(v, t);
    [b, a]
        .into_iter()
        .flatten()
        .map(|i| v[i].t_ns - t)
        .min_by_key(|d| d.abs())
        .map(|d| d as f64 * 1e-6)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(ts: &[i64]) -> Vec<Stamped<()>> {
        ts.iter().map(|&t_ns| Stamped { t_ns, msg: () }).collect()
    }

    #[test]
    fn matching_interpolates_falls_back_to_nearest_and_reports_gaps() {
        let v = series(&[0, 100, 200, 1000]);
        let i = MatchMode::Interpolate;
        assert_eq!(match_time(&v, 150, 60, i), Ok(Matched::Between(1, 2, 0.5)));
        assert_eq!(match_time(&v, 100, 0, i), Ok(Matched::Nearest(1)));
        // Only one neighbour within the tolerance: the nearest.
        assert_eq!(match_time(&v, 230, 40, i), Ok(Matched::Nearest(2)));
        assert_eq!(
            match_time(&v, 150, 60, MatchMode::Nearest),
            Ok(Matched::Nearest(1))
        );
        assert_eq!(match_time(&v, 600, 100, i), Err(Some(400.0 * 1e-6)));
        assert_eq!(match_time(&v, -50, 40, i), Err(Some(50.0 * 1e-6)));
        assert_eq!(match_time(&series(&[]), 5, 40, i), Err(None));
    }

    #[test]
    fn sorting_counts_stamps_that_go_back_in_time() {
        let mut v = series(&[3, 1, 2, 4]);
        assert_eq!(sort_stamped(&mut v), 2);
        assert_eq!(v.iter().map(|s| s.t_ns).collect::<Vec<_>>(), [1, 2, 3, 4]);
        assert_eq!(sort_stamped(&mut v), 0);
    }

    #[test]
    fn joint_states_interpolate_linearly_or_take_the_nearest() {
        let states = vec![
            Stamped {
                t_ns: 0,
                msg: ArmQ::zeros(7),
            },
            Stamped {
                t_ns: 100,
                msg: [1.0f32; 7].into(),
            },
        ];
        let (q, m) = match_joints(&states, 25, 100, MatchMode::Interpolate).unwrap();
        assert_eq!(m, Matched::Between(0, 1, 0.25));
        assert_eq!(q, [0.25f32; 7]);
        let (q, m) = match_joints(&states, 25, 100, MatchMode::Nearest).unwrap();
        assert_eq!(m, Matched::Nearest(0));
        assert_eq!(q, [0.0f32; 7]);
        assert_eq!(
            match_joints(&states, 300, 100, MatchMode::Interpolate),
            Err(Some(200.0 * 1e-6))
        );
        assert_eq!(nearest_offset_ms(&states, 30), Some(-30.0 * 1e-6));
        assert_eq!(nearest_offset_ms(&series(&[]), 30), None);
    }
}
