//! acc_Match (the paper's eq. 4): the share of single-view points that have a complete-cloud
//! point within radius r, both clouds in one frame; nearest neighbours from a kiddo k-d tree.

use crate::error::{Error, Result};
use crate::math::Pt3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::Serialize;

/// A k-d tree over a cloud's points for nearest-neighbour and radius queries.
///
/// Points are stored rotated so that world z maps to the (1, 1, 1) diagonal: a k-d tree cycles
/// its split axes, and tabletop clouds are dominated by a horizontal plane, which axis-aligned
/// splits on z cannot separate (queries then visit many leaves; measured 4–9× slower). A
/// rotation keeps every distance.
pub struct CloudIndex {
    tree: Option<ImmutableKdTree<f32, 3>>,
    len: usize,
    skew: Matrix3<f32>,
}

impl std::fmt::Debug for CloudIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "CloudIndex({} points)", self.len)
    }
}

impl CloudIndex {
    /// Builds the index (an empty cloud gives an index that finds nothing).
    pub fn new(points: &[Pt3]) -> Result<Self> {
        let skew = *Rotation3::rotation_between(&Vector3::z(), &Vector3::new(1.0, 1.0, 1.0))
            .expect("z and the diagonal are not opposite")
            .matrix();
        if points.is_empty() {
            return Ok(CloudIndex {
                tree: None,
                len: 0,
                skew,
            });
        }
        if points.len() > u32::MAX as usize {
            return Err(Error::invalid("k-d tree", "more than 2³² points"));
        }
        let coords: Vec<[f32; 3]> = points.iter().map(|p| skewed(&skew, p)).collect();
        if coords.iter().flatten().any(|v| !v.is_finite()) {
            return Err(Error::invalid(
                "k-d tree",
                "a point has a NaN or infinite coordinate",
            ));
        }
        let tree = ImmutableKdTree::new_from_slice(&coords)
            .map_err(|e| Error::invalid("k-d tree", format!("construction failed: {e:?}")))?;
        Ok(CloudIndex {
            tree: Some(tree),
            len: points.len(),
            skew,
        })
    }

    /// Number of indexed points.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when the index holds no points.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The nearest indexed point to `p`: its index and distance (m).
    pub fn nearest(&self, p: &Pt3) -> Option<(usize, f32)> {
        let tree = self.tree.as_ref()?;
        let n = tree
            .query(&skewed(&self.skew, p))
            .nearest_one::<SquaredEuclidean<f32>>()
            .execute();
        Some((n.item as usize, n.distance.sqrt()))
    }

    /// Indices of the indexed points within `radius` of `p` (inclusive), in no order.
    pub fn within(&self, p: &Pt3, radius: f32) -> Vec<usize> {
        let Some(tree) = self.tree.as_ref() else {
            return Vec::new();
        };
        tree.query(&skewed(&self.skew, p))
            .within::<SquaredEuclidean<f32>>(radius * radius)
            .unsorted()
            .execute()
            .into_iter()
            .map(|n| n.item as usize)
            .collect()
    }

    /// Distance (m) from each query to its nearest indexed point (infinite for an empty
    /// index), split over `threads`.
    pub fn nearest_distances(&self, queries: &[Pt3], threads: usize) -> Vec<f32> {
        let one = |q: &[Pt3]| -> Vec<f32> {
            q.iter()
                .map(|p| self.nearest(p).map_or(f32::INFINITY, |n| n.1))
                .collect()
        };
        let threads = threads.clamp(1, queries.len().div_ceil(2048).max(1));
        if threads == 1 {
            return one(queries);
        }
        let per = queries.len().div_ceil(threads);
        std::thread::scope(|s| {
            let handles: Vec<_> = queries
                .chunks(per)
                .map(|c| s.spawn(move || one(c)))
                .collect();
            handles
                .into_iter()
                .flat_map(|h| h.join().expect("nearest-neighbour thread panicked"))
                .collect()
        })
    }
}

/// `p` rotated by `m`, as a plain array.
#[inline]
fn skewed(m: &Matrix3<f32>, p: &Pt3) -> [f32; 3] {
    let q = m * p.coords;
    [q.x, q.y, q.z]
}

/// acc_Match over a list of radii: matched counts out of `total` single-view points.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct AccMatch {
    /// Search radii (m), ascending as given.
    pub radii: Vec<f32>,
    /// Single-view points with a complete-cloud point within each radius.
    pub matched: Vec<usize>,
    /// Single-view points queried.
    pub total: usize,
}

impl AccMatch {
    /// Counts from nearest-neighbour distances.
    pub fn from_distances(distances: &[f32], radii: &[f32]) -> Self {
        AccMatch {
            radii: radii.to_vec(),
            matched: radii
                .iter()
                .map(|&r| distances.iter().filter(|&&d| d <= r).count())
                .collect(),
            total: distances.len(),
        }
    }

    /// acc_Match per radius, `None` when there were no single-view points.
    pub fn values(&self) -> Vec<Option<f64>> {
        self.matched
            .iter()
            .map(|&m| (self.total > 0).then(|| m as f64 / self.total as f64))
            .collect()
    }

    /// acc_Match at radius index `i`.
    pub fn value(&self, i: usize) -> Option<f64> {
        self.values().get(i).copied().flatten()
    }

    /// Adds another count over the same radii (pooling points of several views).
    pub fn add(&mut self, other: &AccMatch) {
        if self.radii.is_empty() && self.total == 0 {
            *self = other.clone();
            return;
        }
        assert_eq!(self.radii, other.radii, "acc_Match radii differ");
        for (a, b) in self.matched.iter_mut().zip(&other.matched) {
            *a += b;
        }
        self.total += other.total;
    }
}

/// acc_Match (eq. 4) of a single-view cloud against an indexed complete cloud, per radius.
pub fn acc_match(single: &[Pt3], complete: &CloudIndex, radii: &[f32], threads: usize) -> AccMatch {
    AccMatch::from_distances(&complete.nearest_distances(single, threads), radii)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Vec3;
    use crate::rng::Rng;

    fn grid(step: f32, n: usize) -> Vec<Pt3> {
        let mut v = Vec::new();
        for i in 0..n {
            for j in 0..n {
                v.push(Pt3::new(i as f32 * step, j as f32 * step, 0.0));
            }
        }
        v
    }

    #[test]
    fn self_match_is_one_and_shift_lowers_it() {
        let pts = grid(0.001, 100);
        let index = CloudIndex::new(&pts).unwrap();
        let radii = [0.0005, 0.001, 0.002];
        let a = acc_match(&pts, &index, &radii, 2);
        assert_eq!(a.values(), vec![Some(1.0); 3]);
        // Shifted 1.5 mm off the plane: nothing within 1 mm, everything within 2 mm.
        let off: Vec<Pt3> = pts
            .iter()
            .map(|p| p + Vec3::new(0.0, 0.0, 0.0015))
            .collect();
        let b = acc_match(&off, &index, &radii, 2);
        assert_eq!(b.values(), vec![Some(0.0), Some(0.0), Some(1.0)]);
        // Shifted 5 cm sideways: only the overlapping half of the grid still matches.
        let side: Vec<Pt3> = pts.iter().map(|p| p + Vec3::new(0.05, 0.0, 0.0)).collect();
        let c = acc_match(&side, &index, &radii, 1);
        assert!((c.value(0).unwrap() - 0.5).abs() < 0.02, "{c:?}");
    }

    #[test]
    fn nearest_agrees_with_brute_force() {
        let mut rng = Rng::new(3);
        let pts: Vec<Pt3> = (0..3000)
            .map(|_| Pt3::new(rng.f32(), rng.f32(), rng.f32()))
            .collect();
        let index = CloudIndex::new(&pts).unwrap();
        for _ in 0..200 {
            let q = Pt3::new(rng.f32(), rng.f32(), rng.f32());
            let (i, d) = index.nearest(&q).unwrap();
            let best = pts
                .iter()
                .map(|p| (p - q).norm())
                .fold(f32::INFINITY, f32::min);
            assert!((d - best).abs() < 1e-6 && ((pts[i] - q).norm() - best).abs() < 1e-6);
            let mut w = index.within(&q, 0.1);
            w.sort();
            let brute: Vec<usize> = (0..pts.len())
                .filter(|&k| (pts[k] - q).norm() <= 0.1)
                .collect();
            assert_eq!(w, brute);
        }
    }

    #[test]
    fn empty_clouds() {
        let empty = CloudIndex::new(&[]).unwrap();
        assert!(empty.nearest(&Pt3::origin()).is_none());
        let a = acc_match(&[Pt3::origin()], &empty, &[0.01], 2);
        assert_eq!(a.values(), vec![Some(0.0)]);
        let index = CloudIndex::new(&[Pt3::origin()]).unwrap();
        assert_eq!(acc_match(&[], &index, &[0.01], 2).values(), vec![None]);
        assert!(CloudIndex::new(&[Pt3::new(f32::NAN, 0.0, 0.0)]).is_err());
        let mut sum = AccMatch::default();
        sum.add(&acc_match(&[Pt3::origin()], &index, &[0.01], 1));
        sum.add(&acc_match(&[Pt3::new(1.0, 0.0, 0.0)], &index, &[0.01], 1));
        assert_eq!(sum.values(), vec![Some(0.5)]);
    }
}
