//! The candidate sampler's inner loops: a neighbourhood in a hand's frame as three coordinate
//! arrays in groups of points with their bounds, each group that can reach a box scanned
//! against it in fixed-width lanes without branches (the compiler vectorises them, 8 wide where
//! the CPU has AVX2, found at run time); the same comparisons as a point-by-point loop over
//! every point, so the results are exact on either path. The neighbourhood arrives in the
//! cloud index's cell order, so a group's points lie close together and most groups miss a
//! finger box.

use crate::robot::gripper::GraspBox;

/// Points per lane group.
const LANES: usize = 8;
/// Points per group: between two checks for a collision (the scan stops at the first group
/// with one), and per bounding box.
const GROUP: usize = 64;

/// Points relative to a hand's sample point: approach (x), closing (y) and axis (z)
/// coordinates, one array each.
#[derive(Clone, Debug, Default)]
pub struct Rel {
    /// Along the approach.
    pub x: Vec<f32>,
    /// Along the closing axis.
    pub y: Vec<f32>,
    /// Along the curvature axis.
    pub z: Vec<f32>,
}

impl Rel {
    /// Removes every point.
    pub fn clear(&mut self) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
    }

    /// Appends one point.
    pub fn push(&mut self, [x, y, z]: [f32; 3]) {
        self.x.push(x);
        self.y.push(y);
        self.z.push(z);
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// True without points.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}

/// A group's bounds: the least and greatest x, y and z of its points.
#[derive(Clone, Copy, Debug)]
struct Bounds {
    lo: [f32; 3],
    hi: [f32; 3],
}

/// A neighbourhood turned into one hand orientation's frame, with the bounds of each group of
/// [`GROUP`] points.
#[derive(Clone, Debug, Default)]
pub struct Turned {
    /// The points.
    pub points: Rel,
    bounds: Vec<Bounds>,
}

impl Turned {
    /// Replaces the points with those of `from` turned by (cos, sin) = (`c`, `s`):
    /// (x, y) → (−(c x + s y), −c y + s x), z kept; only those with x in `xb` and y in `yb`
    /// stay, in `from`'s order (written for every point, kept by advancing the end: no
    /// branch to mispredict).
    pub fn turn_from(&mut self, from: &Rel, c: f32, s: f32, xb: (f32, f32), yb: (f32, f32)) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { x86::turn(self, from, c, s, xb, yb) };
        }
        self.turn_any(from, c, s, xb, yb)
    }

    /// [`Turned::turn_from`] for any CPU.
    fn turn_any(&mut self, from: &Rel, c: f32, s: f32, xb: (f32, f32), yb: (f32, f32)) {
        let n = from.len();
        let to = &mut self.points;
        for v in [&mut to.x, &mut to.y, &mut to.z] {
            v.clear();
            v.resize(n + 1, 0.0);
        }
        let mut k = 0;
        for ((u, v), w) in from.x.iter().zip(&from.y).zip(&from.z) {
            let (qx, qy) = (-(c * u + s * v), -c * v + s * u);
            to.x[k] = qx;
            to.y[k] = qy;
            to.z[k] = *w;
            k += usize::from((qx >= xb.0) & (qx <= xb.1) & (qy >= yb.0) & (qy <= yb.1));
        }
        for v in [&mut to.x, &mut to.y, &mut to.z] {
            v.truncate(k);
        }
        self.set_bounds(range);
    }

    /// Each group's bounds, by `range` (the least and greatest of a slice).
    #[inline(always)]
    fn set_bounds(&mut self, range: impl Fn(&[f32]) -> (f32, f32)) {
        let to = &self.points;
        self.bounds.clear();
        for ((x, y), z) in
            to.x.chunks(GROUP)
                .zip(to.y.chunks(GROUP))
                .zip(to.z.chunks(GROUP))
        {
            let (rx, ry, rz) = (range(x), range(y), range(z));
            self.bounds.push(Bounds {
                lo: [rx.0, ry.0, rz.0],
                hi: [rx.1, ry.1, rz.1],
            });
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True without points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Group `g`'s coordinate slices.
    fn group(&self, g: usize) -> (&[f32], &[f32], &[f32]) {
        let p = &self.points;
        let r = g * GROUP..((g + 1) * GROUP).min(p.len());
        (&p.x[r.clone()], &p.y[r.clone()], &p.z[r])
    }
}

/// The least and greatest of `v`.
fn range(v: &[f32]) -> (f32, f32) {
    v.iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &a| {
            (lo.min(a), hi.max(a))
        })
}

/// [`Turned::turn_from`] in AVX2 intrinsics: eight points turned, tested and packed to the
/// front of a register (a table of the 256 keep-masks' permutations) at a time, with the same
/// products and sums (no fused multiply-add), so the points are bit for bit the portable ones.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{Rel, Turned, LANES};
    use std::arch::x86_64::*;

    /// For each 8-bit keep-mask, the lanes to keep, in order.
    static PACK: [[u32; 8]; 256] = pack_table();

    const fn pack_table() -> [[u32; 8]; 256] {
        let mut t = [[0u32; 8]; 256];
        let mut m = 0;
        while m < 256 {
            let (mut i, mut k) = (0, 0);
            while i < 8 {
                if m & (1 << i) != 0 {
                    t[m][k] = i as u32;
                    k += 1;
                }
                i += 1;
            }
            m += 1;
        }
        t
    }

    /// [`Turned::turn_from`]; the CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn turn(
        t: &mut Turned,
        from: &Rel,
        c: f32,
        s: f32,
        xb: (f32, f32),
        yb: (f32, f32),
    ) {
        let n = from.len();
        let to = &mut t.points;
        for v in [&mut to.x, &mut to.y, &mut to.z] {
            v.clear();
            v.resize(n + LANES, 0.0);
        }
        let whole = n - n % LANES;
        let (cv, sv) = (_mm256_set1_ps(c), _mm256_set1_ps(s));
        let (x0, x1) = (_mm256_set1_ps(xb.0), _mm256_set1_ps(xb.1));
        let (y0, y1) = (_mm256_set1_ps(yb.0), _mm256_set1_ps(yb.1));
        let sign = _mm256_set1_ps(-0.0);
        let mut k = 0;
        let mut i = 0;
        while i < whole {
            // SAFETY: i + 8 ≤ n for the loads, k + 8 ≤ n + 8 for the stores.
            let u = _mm256_loadu_ps(from.x.as_ptr().add(i));
            let v = _mm256_loadu_ps(from.y.as_ptr().add(i));
            let w = _mm256_loadu_ps(from.z.as_ptr().add(i));
            let qx = _mm256_xor_ps(
                sign,
                _mm256_add_ps(_mm256_mul_ps(cv, u), _mm256_mul_ps(sv, v)),
            );
            let qy = _mm256_add_ps(
                _mm256_mul_ps(_mm256_xor_ps(sign, cv), v),
                _mm256_mul_ps(sv, u),
            );
            let keep = _mm256_and_ps(
                _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GE_OQ>(qx, x0),
                    _mm256_cmp_ps::<_CMP_LE_OQ>(qx, x1),
                ),
                _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GE_OQ>(qy, y0),
                    _mm256_cmp_ps::<_CMP_LE_OQ>(qy, y1),
                ),
            );
            let m = _mm256_movemask_ps(keep) as usize;
            let perm = _mm256_loadu_si256(PACK[m].as_ptr() as *const __m256i);
            _mm256_storeu_ps(to.x.as_mut_ptr().add(k), _mm256_permutevar8x32_ps(qx, perm));
            _mm256_storeu_ps(to.y.as_mut_ptr().add(k), _mm256_permutevar8x32_ps(qy, perm));
            _mm256_storeu_ps(to.z.as_mut_ptr().add(k), _mm256_permutevar8x32_ps(w, perm));
            k += m.count_ones() as usize;
            i += LANES;
        }
        for i in whole..n {
            let (u, v, w) = (from.x[i], from.y[i], from.z[i]);
            let (qx, qy) = (-(c * u + s * v), -c * v + s * u);
            to.x[k] = qx;
            to.y[k] = qy;
            to.z[k] = w;
            k += usize::from((qx >= xb.0) & (qx <= xb.1) & (qy >= yb.0) & (qy <= yb.1));
        }
        for v in [&mut to.x, &mut to.y, &mut to.z] {
            v.truncate(k);
        }
        t.set_bounds(|v| range(v));
    }

    /// The least and greatest of `v`; the CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    unsafe fn range(v: &[f32]) -> (f32, f32) {
        let whole = v.len() - v.len() % LANES;
        let (mut lo, mut hi) = (
            _mm256_set1_ps(f32::INFINITY),
            _mm256_set1_ps(f32::NEG_INFINITY),
        );
        let mut i = 0;
        while i < whole {
            // SAFETY: i + 8 ≤ len.
            let a = _mm256_loadu_ps(v.as_ptr().add(i));
            lo = _mm256_min_ps(lo, a);
            hi = _mm256_max_ps(hi, a);
            i += LANES;
        }
        let (mut l, mut h) = ([0f32; LANES], [0f32; LANES]);
        _mm256_storeu_ps(l.as_mut_ptr(), lo);
        _mm256_storeu_ps(h.as_mut_ptr(), hi);
        let (mut l, mut h) = (
            l.iter().fold(f32::INFINITY, |m, &a| m.min(a)),
            h.iter().fold(f32::NEG_INFINITY, |m, &a| m.max(a)),
        );
        for &a in &v[whole..] {
            l = l.min(a);
            h = h.max(a);
        }
        (l, h)
    }
}

/// Whether no point within `bd` can be inside box `b` at depth `s` and placement `t`, nor on
/// its far x face below `s`: the group lies outside the box's y-z face, or wholly behind the
/// box (the same roundings as the point tests, which are monotone, so the skip is exact).
#[inline(always)]
fn misses(bd: &Bounds, b: &GraspBox, t: f32, s: f32) -> bool {
    (bd.hi[1] + t < b.min.y)
        | (bd.lo[1] + t > b.max.y)
        | (bd.hi[2] < b.min.z)
        | (bd.lo[2] > b.max.z)
        | (b.min.x - bd.hi[0] > s)
}

/// With the hand at placement `t` along the closing axis: `None` if a point lies inside a box
/// at depth `s` (a box B holds the point (x, y, z) at depth d when B.min.x ≤ x + d ≤ B.max.x
/// and (y + t, z) is in B's y-z face), else the largest depth below `s` at which a point is
/// on a box's far x face (−∞ if none): the hand is free between that and `s`.
pub fn blocking(rel: &Turned, boxes: &[GraspBox], t: f32, s: f32) -> Option<f32> {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { blocking_avx2(rel, boxes, t, s) };
    }
    blocking_any(rel, boxes, t, s)
}

/// [`blocking`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn blocking_avx2(rel: &Turned, boxes: &[GraspBox], t: f32, s: f32) -> Option<f32> {
    blocking_any(rel, boxes, t, s)
}

/// [`blocking`] for any CPU.
#[inline(always)]
fn blocking_any(rel: &Turned, boxes: &[GraspBox], t: f32, s: f32) -> Option<f32> {
    let mut block = f32::NEG_INFINITY;
    for (g, bd) in rel.bounds.iter().enumerate() {
        let (x, y, z) = rel.group(g);
        let mut hit = false;
        for b in boxes {
            if misses(bd, b, t, s) {
                continue;
            }
            let (h, m) = scan_box(x, y, z, b, t, s);
            hit |= h;
            block = block.max(m);
        }
        if hit {
            return None;
        }
    }
    Some(block)
}

/// One box over a group of points: whether one is inside at depth `s`, and the largest far-face
/// depth below `s` of those in the box's y-z face.
#[inline(always)]
fn scan_box(x: &[f32], y: &[f32], z: &[f32], b: &GraspBox, t: f32, s: f32) -> (bool, f32) {
    let one = |x: f32, y: f32, z: f32, hit: &mut u32, blk: &mut f32| {
        let yy = y + t;
        let face = (yy >= b.min.y) & (yy <= b.max.y) & (z >= b.min.z) & (z <= b.max.z);
        let (lo, hi) = (b.min.x - x, b.max.x - x);
        *hit |= u32::from(face & (s >= lo) & (s <= hi));
        let more = face & (hi < s) & (hi > *blk);
        *blk = if more { hi } else { *blk };
    };
    let mut hit = [0u32; LANES];
    let mut blk = [f32::NEG_INFINITY; LANES];
    let whole = x.len() - x.len() % LANES;
    for ((xs, ys), zs) in x[..whole]
        .chunks_exact(LANES)
        .zip(y[..whole].chunks_exact(LANES))
        .zip(z[..whole].chunks_exact(LANES))
    {
        for (((x, y), z), (h, m)) in xs.iter().zip(ys).zip(zs).zip(hit.iter_mut().zip(&mut blk)) {
            one(*x, *y, *z, h, m);
        }
    }
    for ((x, y), z) in x[whole..].iter().zip(&y[whole..]).zip(&z[whole..]) {
        one(*x, *y, *z, &mut hit[0], &mut blk[0]);
    }
    (
        hit.iter().any(|&h| h != 0),
        blk.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b)),
    )
}

/// Points inside `region` with the hand at depth `s` and placement `t`.
pub fn count_in(rel: &Turned, region: &GraspBox, s: f32, t: f32) -> u32 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { count_in_avx2(rel, region, s, t) };
    }
    count_in_any(rel, region, s, t)
}

/// [`count_in`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn count_in_avx2(rel: &Turned, region: &GraspBox, s: f32, t: f32) -> u32 {
    count_in_any(rel, region, s, t)
}

/// [`count_in`] for any CPU: over the groups whose bounds meet the region.
#[inline(always)]
fn count_in_any(rel: &Turned, region: &GraspBox, s: f32, t: f32) -> u32 {
    let one = |x: f32, y: f32, z: f32| -> u32 {
        let (gx, gy) = (x + s, y + t);
        u32::from(
            (gx >= region.min.x)
                & (gx <= region.max.x)
                & (gy >= region.min.y)
                & (gy <= region.max.y)
                & (z >= region.min.z)
                & (z <= region.max.z),
        )
    };
    let mut count = [0u32; LANES];
    let mut tail = 0;
    for (g, bd) in rel.bounds.iter().enumerate() {
        let outside = (bd.hi[0] + s < region.min.x)
            | (bd.lo[0] + s > region.max.x)
            | (bd.hi[1] + t < region.min.y)
            | (bd.lo[1] + t > region.max.y)
            | (bd.hi[2] < region.min.z)
            | (bd.lo[2] > region.max.z);
        if outside {
            continue;
        }
        let (x, y, z) = rel.group(g);
        let whole = x.len() - x.len() % LANES;
        for ((xs, ys), zs) in x[..whole]
            .chunks_exact(LANES)
            .zip(y[..whole].chunks_exact(LANES))
            .zip(z[..whole].chunks_exact(LANES))
        {
            for (((x, y), z), c) in xs.iter().zip(ys).zip(zs).zip(&mut count) {
                *c += one(*x, *y, *z);
            }
        }
        tail += x[whole..]
            .iter()
            .zip(&y[whole..])
            .zip(&z[whole..])
            .map(|((x, y), z)| one(*x, *y, *z))
            .sum::<u32>();
    }
    count.iter().sum::<u32>() + tail
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Pt3;
    use crate::rng::Rng;

    /// The point-by-point loop the lanes replace.
    fn blocking_scalar(pts: &[[f32; 3]], boxes: &[GraspBox], t: f32, s: f32) -> Option<f32> {
        let mut block = f32::NEG_INFINITY;
        for &[qx, qy, qz] in pts {
            let yy = qy + t;
            for b in boxes {
                if yy >= b.min.y && yy <= b.max.y && qz >= b.min.z && qz <= b.max.z {
                    let (lo, hi) = (b.min.x - qx, b.max.x - qx);
                    if s >= lo && s <= hi {
                        return None;
                    }
                    if hi < s && hi > block {
                        block = hi;
                    }
                }
            }
        }
        Some(block)
    }

    #[test]
    fn group_bounds_and_lanes_give_the_point_by_point_answers() {
        let g = crate::robot::GripperGeometry::default();
        let boxes = g.boxes(g.max_opening);
        let region = g.closing_region(g.max_opening);
        let mut rng = Rng::new(5);
        let (mut free, mut hit, mut counted) = (0, 0, 0);
        let (mut skipped, mut scanned) = (0, 0);
        let bands = [
            ((-0.065, 0.045), (-0.0765, 0.0765)),
            ((-0.05, 0.04), (-0.06, 0.02)),
            ((-0.05, 0.04), (0.01, 0.01)),
        ];
        for n in [0usize, 1, 7, 8, 9, 63, 64, 65, 300, 2000] {
            for _ in 0..40 {
                let mut pts: Vec<[f32; 3]> = (0..n)
                    .map(|_| std::array::from_fn(|_| rng.range(-0.12, 0.12)))
                    .collect();
                // Half the time in cells, as the cloud index gives them: groups lie close
                // together, so the bounds skip most of them.
                if rng.below(2) == 0 {
                    pts.sort_by_key(|q| q.map(|v| ((v + 0.12) / 0.03) as u32));
                }
                let mut rel = Rel::default();
                pts.iter().for_each(|&p| rel.push(p));
                let phi = rng.range(-1.6, 1.6);
                let (sn, c) = phi.sin_cos();
                let (xb, yb) = bands[rng.below(bands.len())];
                let mut turned = Turned::default();
                turned.turn_from(&rel, c, sn, xb, yb);
                let kept: Vec<[f32; 3]> = pts
                    .iter()
                    .map(|&[u, v, w]| [-(c * u + sn * v), -c * v + sn * u, w])
                    .filter(|q| q[0] >= xb.0 && q[0] <= xb.1 && q[1] >= yb.0 && q[1] <= yb.1)
                    .collect();
                let p = &turned.points;
                let got: Vec<[f32; 3]> = (0..turned.len())
                    .map(|i| [p.x[i], p.y[i], p.z[i]])
                    .collect();
                assert_eq!(got, kept, "the turned points in order, n = {n}");
                let mut portable = Turned::default();
                portable.turn_any(&rel, c, sn, xb, yb);
                let bits = |t: &Turned| {
                    let p = &t.points;
                    let b: Vec<[u32; 6]> = t
                        .bounds
                        .iter()
                        .map(|b| [b.lo, b.hi].concat().try_into().unwrap())
                        .map(|b: [f32; 6]| b.map(f32::to_bits))
                        .collect();
                    (
                        p.x.iter()
                            .chain(&p.y)
                            .chain(&p.z)
                            .map(|v| v.to_bits())
                            .collect::<Vec<_>>(),
                        b,
                    )
                };
                assert_eq!(bits(&turned), bits(&portable), "portable turn, n = {n}");
                for _ in 0..4 {
                    let (t, s) = (rng.range(-0.035, 0.035), rng.range(-0.05, 0.05));
                    let want = blocking_scalar(&kept, &boxes, t, s);
                    for bd in &turned.bounds {
                        for b in &boxes {
                            if misses(bd, b, t, s) {
                                skipped += 1;
                            } else {
                                scanned += 1;
                            }
                        }
                    }
                    assert_eq!(blocking(&turned, &boxes, t, s), want, "n = {n}");
                    assert_eq!(
                        blocking_any(&turned, &boxes, t, s),
                        want,
                        "portable, n = {n}"
                    );
                    if want.is_some() {
                        free += 1;
                    } else {
                        hit += 1;
                    }
                    let count = kept
                        .iter()
                        .filter(|q| region.contains(&Pt3::new(q[0] + s, q[1] + t, q[2])))
                        .count() as u32;
                    counted += usize::from(count > 0);
                    assert_eq!(count_in(&turned, &region, s, t), count, "n = {n}");
                    assert_eq!(
                        count_in_any(&turned, &region, s, t),
                        count,
                        "portable, n = {n}"
                    );
                }
            }
        }
        assert!(
            free > 20 && hit > 20 && counted > 20 && skipped > 1000 && scanned > 1000,
            "every outcome exercised: {free} free, {hit} hit, {counted} with points between, \
             {skipped} group-box pairs skipped, {scanned} scanned"
        );
    }
}
