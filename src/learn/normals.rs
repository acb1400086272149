//! Normal estimation for crops that come without normals (GPD's image channels need them):
//! PCA of the k nearest neighbours, oriented away from the crop's centroid.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use super::samples::Samples;

/// Neighbours per point.
pub const K: usize = 10;

/// Unit normals of one crop's points.
pub fn estimate(points: &[[f32; 3]]) -> Vec<[f32; 3]> {
    let n = points.len();
    if n == 0 {
        return Vec::new();
    }
    let v: Vec<Vector3<f32>> = points
        .iter()
        .map(|p| Vector3::new(p[0], p[1], p[2]))
        .collect();
    let centroid = v.iter().sum::<Vector3<f32>>() / n as f32;
    let k = K.min(n);
    let mut d = vec![(0f32, 0usize); n];
    v.iter()
        .map(|p| {
            for (j, q) in v.iter().enumerate() {
                d[j] = ((p - q).norm_squared(), j);
            }
            if k < n {
                d.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
            }
            let nb = &d[..k];
            let mean = nb.iter().map(|&(_, j)| v[j]).sum::<Vector3<f32>>() / k as f32;
            let mut cov = Matrix3::zeros();
            for &(_, j) in nb {
                let e = v[j] - mean;
                cov += e * e.transpose();
            }
            let eig = SymmetricEigen::new(cov);
            let i = eig.eigenvalues.imin();
            let mut nrm: Vector3<f32> = eig.eigenvectors.column(i).into_owned();
            if !nrm.iter().all(|x| x.is_finite()) || nrm.norm() < 1e-6 {
                nrm = Vector3::x();
            }
            if nrm.dot(&(p - centroid)) < 0.0 {
                nrm = -nrm;
            }
            let nrm = nrm.normalize();
            [nrm.x, nrm.y, nrm.z]
        })
        .collect()
}

/// `s` with normals: kept if present, otherwise estimated per crop on all cores.
pub fn ensure(s: &Samples) -> std::borrow::Cow<'_, Samples> {
    if s.normals.is_some() || s.is_empty() {
        return std::borrow::Cow::Borrowed(s);
    }
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let per = s.len().div_ceil(threads);
    let parts: Vec<Vec<[f32; 3]>> = std::thread::scope(|sc| {
        let hs: Vec<_> = (0..s.len())
            .collect::<Vec<_>>()
            .chunks(per)
            .map(|ids| {
                let ids = ids.to_vec();
                sc.spawn(move || {
                    ids.iter()
                        .flat_map(|&i| estimate(s.crop(i)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        hs.into_iter()
            .map(|h| h.join().expect("normals thread"))
            .collect()
    });
    let mut out = s.clone();
    out.normals = Some(parts.concat());
    std::borrow::Cow::Owned(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plane_normals_point_outward() {
        // Two parallel planes y = ±0.02: normals ±y, away from the centroid.
        let mut pts = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                let (x, z) = (i as f32 * 0.003, j as f32 * 0.002);
                pts.push([x, -0.02, z]);
                pts.push([x, 0.02, z]);
            }
        }
        let n = estimate(&pts);
        for (p, n) in pts.iter().zip(&n) {
            assert!((n[1] - p[1].signum()).abs() < 1e-3, "{p:?} {n:?}");
        }
    }
}
