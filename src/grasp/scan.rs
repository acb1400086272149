//! The candidate sampler's inner loops: a neighbourhood in a hand's frame as three coordinate
//! arrays, scanned against the hand's boxes in fixed-width lanes without branches (the
//! compiler vectorises them, 8 wide where the CPU has AVX2, found at run time); the same
//! comparisons as a point-by-point loop, so the results are exact on either path.

use crate::robot::gripper::GraspBox;

/// Points per lane group.
const LANES: usize = 8;
/// Points between two checks for a collision (the scan stops at the first group with one).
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

    /// Replaces the points with those of `from` turned by (cos, sin) = (`c`, `s`):
    /// (x, y) → (−(c x + s y), −c y + s x), z kept; only those with x in `xb` and y in `yb`
    /// stay, in `from`'s order (written for every point, kept by advancing the end: no
    /// branch to mispredict).
    pub fn turn_from(&mut self, from: &Rel, c: f32, s: f32, xb: (f32, f32), yb: (f32, f32)) {
        let n = from.len();
        for v in [&mut self.x, &mut self.y, &mut self.z] {
            v.clear();
            v.resize(n + 1, 0.0);
        }
        let mut k = 0;
        for ((u, v), w) in from.x.iter().zip(&from.y).zip(&from.z) {
            let (qx, qy) = (-(c * u + s * v), -c * v + s * u);
            self.x[k] = qx;
            self.y[k] = qy;
            self.z[k] = *w;
            k += usize::from((qx >= xb.0) & (qx <= xb.1) & (qy >= yb.0) & (qy <= yb.1));
        }
        for v in [&mut self.x, &mut self.y, &mut self.z] {
            v.truncate(k);
        }
    }
}

/// With the hand at placement `t` along the closing axis: `None` if a point lies inside a box
/// at depth `s` (a box B holds the point (x, y, z) at depth d when B.min.x ≤ x + d ≤ B.max.x
/// and (y + t, z) is in B's y-z face), else the largest depth below `s` at which a point is
/// on a box's far x face (−∞ if none): the hand is free between that and `s`.
pub fn blocking(rel: &Rel, boxes: &[GraspBox], t: f32, s: f32) -> Option<f32> {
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
unsafe fn blocking_avx2(rel: &Rel, boxes: &[GraspBox], t: f32, s: f32) -> Option<f32> {
    blocking_any(rel, boxes, t, s)
}

/// [`blocking`] for any CPU.
#[inline(always)]
fn blocking_any(rel: &Rel, boxes: &[GraspBox], t: f32, s: f32) -> Option<f32> {
    let mut block = f32::NEG_INFINITY;
    let n = rel.len();
    let mut start = 0;
    while start < n {
        let end = (start + GROUP).min(n);
        let (x, y, z) = (&rel.x[start..end], &rel.y[start..end], &rel.z[start..end]);
        let mut hit = false;
        for b in boxes {
            let (h, m) = scan_box(x, y, z, b, t, s);
            hit |= h;
            block = block.max(m);
        }
        if hit {
            return None;
        }
        start = end;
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
pub fn count_in(rel: &Rel, region: &GraspBox, s: f32, t: f32) -> u32 {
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
unsafe fn count_in_avx2(rel: &Rel, region: &GraspBox, s: f32, t: f32) -> u32 {
    count_in_any(rel, region, s, t)
}

/// [`count_in`] for any CPU.
#[inline(always)]
fn count_in_any(rel: &Rel, region: &GraspBox, s: f32, t: f32) -> u32 {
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
    let (x, y, z) = (&rel.x, &rel.y, &rel.z);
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
    let tail: u32 = x[whole..]
        .iter()
        .zip(&y[whole..])
        .zip(&z[whole..])
        .map(|((x, y), z)| one(*x, *y, *z))
        .sum();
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
    fn lanes_give_the_point_by_point_answers() {
        let g = crate::robot::GripperGeometry::default();
        let boxes = g.boxes(g.max_opening);
        let region = g.closing_region(g.max_opening);
        let mut rng = Rng::new(5);
        let (mut free, mut hit) = (0, 0);
        for n in [0usize, 1, 7, 8, 9, 63, 64, 65, 300] {
            for _ in 0..40 {
                let pts: Vec<[f32; 3]> = (0..n)
                    .map(|_| std::array::from_fn(|_| rng.range(-0.12, 0.12)))
                    .collect();
                let mut rel = Rel::default();
                pts.iter().for_each(|&p| rel.push(p));
                let (t, s) = (rng.range(-0.03, 0.03), rng.range(-0.05, 0.05));
                let want = blocking_scalar(&pts, &boxes, t, s);
                assert_eq!(blocking(&rel, &boxes, t, s), want, "n = {n}");
                assert_eq!(blocking_any(&rel, &boxes, t, s), want, "portable, n = {n}");
                if want.is_some() {
                    free += 1;
                } else {
                    hit += 1;
                }
                let count = pts
                    .iter()
                    .filter(|q| region.contains(&Pt3::new(q[0] + s, q[1] + t, q[2])))
                    .count() as u32;
                assert_eq!(count_in(&rel, &region, s, t), count, "n = {n}");
                assert_eq!(
                    count_in_any(&rel, &region, s, t),
                    count,
                    "portable, n = {n}"
                );
                let (c, sn) = (rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
                let (xb, yb) = ((-0.05, 0.04), (-0.06, 0.02));
                let mut turned = Rel::default();
                turned.turn_from(&rel, c, sn, xb, yb);
                let want: Vec<[f32; 3]> = pts
                    .iter()
                    .map(|&[u, v, w]| [-(c * u + sn * v), -c * v + sn * u, w])
                    .filter(|q| q[0] >= xb.0 && q[0] <= xb.1 && q[1] >= yb.0 && q[1] <= yb.1)
                    .collect();
                let got: Vec<[f32; 3]> = (0..turned.len())
                    .map(|i| [turned.x[i], turned.y[i], turned.z[i]])
                    .collect();
                assert_eq!(got, want, "turned, n = {n}");
            }
        }
        assert!(
            free > 20 && hit > 20,
            "both outcomes exercised: {free} {hit}"
        );
    }
}
