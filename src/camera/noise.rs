//! A structured-light / stereo depth noise model: axial Gaussian noise growing with z²,
//! dropouts at grazing angles and at depth edges, random dropouts, and quantisation.

use super::raycast::DepthImage;
use crate::rng::Rng;
use serde::{Deserialize, Serialize};

/// Depth noise settings (TOML/JSON); `enabled = false` (the default) leaves depth untouched.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NoiseModel {
    /// Apply the model at all.
    pub enabled: bool,
    /// Constant part of the axial standard deviation, metres: σ(z) = a + b·z².
    pub sigma_a: f32,
    /// Quadratic part of the axial standard deviation, 1/metres.
    pub sigma_b: f32,
    /// Pixels whose incidence cosine is below this are dropped (0 disables).
    pub grazing_cos_min: f32,
    /// Pixels with a 4-neighbour differing by more than this many metres are dropped
    /// (0 disables); neighbours without a return do not count.
    pub edge_jump: f32,
    /// Probability that any returned pixel is dropped at random.
    pub dropout_prob: f32,
    /// Round depth to whole millimetres, as a PNG16 with depth_scale 1000 stores it.
    pub quantize_mm: bool,
}

impl Default for NoiseModel {
    /// Off; when enabled, D435-like: σ ≈ 1 mm at 0.5 m, ≈ 3.4 mm at 1 m.
    fn default() -> Self {
        NoiseModel {
            enabled: false,
            sigma_a: 0.0002,
            sigma_b: 0.0032,
            grazing_cos_min: 0.15,
            edge_jump: 0.01,
            dropout_prob: 0.0,
            quantize_mm: true,
        }
    }
}

impl NoiseModel {
    /// The D435-like settings, switched on.
    pub fn d435() -> Self {
        NoiseModel {
            enabled: true,
            ..Self::default()
        }
    }

    /// Axial standard deviation at depth `z`, metres.
    pub fn sigma(&self, z: f32) -> f32 {
        self.sigma_a + self.sigma_b * z * z
    }

    /// Checks the values are usable.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("sigma_a", self.sigma_a),
            ("sigma_b", self.sigma_b),
            ("edge_jump", self.edge_jump),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} = {v} must be a non-negative number"));
            }
        }
        for (name, v) in [
            ("grazing_cos_min", self.grazing_cos_min),
            ("dropout_prob", self.dropout_prob),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{name} = {v} must be in [0, 1]"));
            }
        }
        Ok(())
    }

    /// Applies the model to `img.depth` in place (ids and cosines keep the noiseless truth).
    /// Masks are computed on the clean depth; the same seed gives the same image.
    pub fn apply(&self, img: &mut DepthImage, rng: &mut Rng) {
        if !self.enabled {
            return;
        }
        let (w, h) = (
            img.intrinsics.width as usize,
            img.intrinsics.height as usize,
        );
        let clean = &img.depth;
        let mut drop = vec![false; clean.len()];
        if self.grazing_cos_min > 0.0 {
            for (i, (&z, &c)) in clean.iter().zip(&img.cos).enumerate() {
                drop[i] |= z > 0.0 && c < self.grazing_cos_min;
            }
        }
        if self.edge_jump > 0.0 {
            mark_edges(clean, w, h, self.edge_jump, &mut drop);
        }
        let mut normals = Normals { rng, spare: None };
        let mut out = Vec::with_capacity(clean.len());
        for (&z, &dropped) in clean.iter().zip(&drop) {
            if z <= 0.0 {
                out.push(0.0);
                continue;
            }
            // Always draw, so one pixel's fate does not shift the others' noise.
            let n = normals.next();
            let rng = &mut *normals.rng;
            let coin = if self.dropout_prob > 0.0 {
                rng.f32()
            } else {
                1.0
            };
            if dropped || coin < self.dropout_prob {
                out.push(0.0);
                continue;
            }
            let mut zn = z + self.sigma(z) * n;
            if self.quantize_mm {
                // zn + 0.5 mm truncated: rounding without a libm call on baseline x86-64.
                zn = ((zn * 1000.0 + 0.5).max(0.0) as u32) as f32 / 1000.0;
            }
            out.push(if zn > 0.0 { zn } else { 0.0 });
        }
        img.depth = out;
    }
}

/// Standard normal samples by Marsaglia's polar method in f32, both outputs of each pair
/// used (no trigonometry; tails reach about 5.5 σ, which a depth noise model does not miss).
struct Normals<'r> {
    rng: &'r mut Rng,
    spare: Option<f32>,
}

impl Normals<'_> {
    fn next(&mut self) -> f32 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        loop {
            let x = 2.0 * self.rng.f32() - 1.0;
            let y = 2.0 * self.rng.f32() - 1.0;
            let s = x * x + y * y;
            if s > 0.0 && s < 1.0 {
                let f = (-2.0 * s.ln() / s).sqrt();
                self.spare = Some(y * f);
                return x * f;
            }
        }
    }
}

/// Marks both pixels of every 4-neighbour pair with returns that differ by more than `jump`.
fn mark_edges(depth: &[f32], w: usize, h: usize, jump: f32, drop: &mut [bool]) {
    let mut mark = |a: usize, b: usize| {
        let (za, zb) = (depth[a], depth[b]);
        if za > 0.0 && zb > 0.0 && (za - zb).abs() > jump {
            drop[a] = true;
            drop[b] = true;
        }
    };
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            if u + 1 < w {
                mark(i, i + 1);
            }
            if v + 1 < h {
                mark(i, i + w);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::raycast::RenderScene;
    use crate::camera::Intrinsics;
    use crate::math::{Iso3, Vec3};
    use rapier3d::parry::shape::SharedShape;

    fn small() -> Intrinsics {
        Intrinsics {
            width: 160,
            height: 120,
            fx: 135.0,
            fy: 135.0,
            cx: 79.5,
            cy: 59.5,
        }
    }

    /// A wall at z = 0.5 in front of the camera (at the world origin, looking along +z).
    fn wall_image() -> DepthImage {
        let scene = RenderScene::from_shapes([(
            Iso3::translation(0.0, 0.0, 0.6),
            SharedShape::cuboid(2.0, 2.0, 0.1),
            1,
        )])
        .unwrap();
        scene.render(&small(), &Iso3::identity(), 3.0).unwrap()
    }

    #[test]
    fn off_by_default() {
        let mut img = wall_image();
        let before = img.depth.clone();
        NoiseModel::default().apply(&mut img, &mut Rng::new(1));
        assert_eq!(img.depth, before);
    }

    #[test]
    fn axial_sigma_matches() {
        let clean = wall_image();
        let cfg = NoiseModel {
            quantize_mm: false,
            ..NoiseModel::d435()
        };
        let mut img = clean.clone();
        cfg.apply(&mut img, &mut Rng::new(5));
        let diffs: Vec<f64> = img
            .depth
            .iter()
            .zip(&clean.depth)
            .map(|(a, b)| (*a - *b) as f64)
            .collect();
        assert!(img.depth.iter().all(|&z| z > 0.0));
        let n = diffs.len() as f64;
        let mean = diffs.iter().sum::<f64>() / n;
        let sd = (diffs.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n).sqrt();
        let want = cfg.sigma(0.5) as f64;
        assert!((want - 0.001).abs() < 1e-4, "sigma(0.5) = {want}");
        assert!((sd / want - 1.0).abs() < 0.05, "sd {sd} vs {want}");
        assert!(mean.abs() < 3.0 * want / n.sqrt() + 1e-6, "mean {mean}");
    }

    #[test]
    fn quantised_and_deterministic() {
        let cfg = NoiseModel::d435();
        let mut a = wall_image();
        let mut b = wall_image();
        cfg.apply(&mut a, &mut Rng::new(9));
        cfg.apply(&mut b, &mut Rng::new(9));
        assert_eq!(a.depth, b.depth);
        assert!(a
            .depth
            .iter()
            .all(|z| ((z * 1000.0) - (z * 1000.0).round()).abs() < 1e-3));
    }

    #[test]
    fn grazing_and_edge_dropouts() {
        // A backdrop wall, a block in front of it (depth edges) and a plate seen edge-on (grazing).
        let wall = (
            Iso3::translation(0.0, 0.0, 1.0),
            SharedShape::cuboid(2.0, 2.0, 0.01),
            1,
        );
        let block = (
            Iso3::translation(0.1, 0.0, 0.5),
            SharedShape::cuboid(0.05, 0.05, 0.05),
            2,
        );
        let plate = (
            Iso3::new(Vec3::new(-0.3, 0.0, 0.8), Vec3::new(0.0, 1.15, 0.0)),
            SharedShape::cuboid(0.2, 0.2, 0.002),
            3,
        );
        let scene = RenderScene::from_shapes([wall, block, plate]).unwrap();
        let clean = scene.render(&small(), &Iso3::identity(), 5.0).unwrap();
        let cfg = NoiseModel {
            sigma_a: 0.0,
            sigma_b: 0.0,
            quantize_mm: false,
            ..NoiseModel::d435()
        };
        let mut img = clean.clone();
        cfg.apply(&mut img, &mut Rng::new(2));
        let (mut grazing, mut edges) = (0, 0);
        for i in 0..img.depth.len() {
            let (z0, z) = (clean.depth[i], img.depth[i]);
            if z0 == 0.0 {
                assert_eq!(z, 0.0);
            } else if clean.cos[i] < cfg.grazing_cos_min {
                assert_eq!(z, 0.0, "grazing pixel {i} kept");
                grazing += 1;
            } else if z == 0.0 {
                edges += 1;
            } else {
                assert_eq!(z, z0);
            }
        }
        assert!(grazing > 0 && edges > 0, "grazing {grazing}, edges {edges}");
        // The block's silhouette against the wall is dropped on both sides.
        let w = 160;
        let mut silhouette = 0;
        for i in 0..img.depth.len() - w - 1 {
            for j in [i + 1, i + w] {
                let pair = [clean.id[i], clean.id[j]];
                if pair.contains(&1) && pair.contains(&2) {
                    assert!(
                        img.depth[i] == 0.0 && img.depth[j] == 0.0,
                        "edge pixels {i}, {j} kept"
                    );
                    silhouette += 1;
                }
            }
        }
        assert!(silhouette > 20, "{silhouette}");
    }

    #[test]
    fn toml_config() {
        let cfg: NoiseModel = toml::from_str("enabled = true\nsigma_b = 0.004").unwrap();
        assert!(
            cfg.enabled && cfg.sigma_b == 0.004 && cfg.sigma_a == NoiseModel::default().sigma_a
        );
        let err = toml::from_str::<NoiseModel>("sigma_c = 1.0")
            .unwrap_err()
            .to_string();
        assert!(err.contains("sigma_c"), "{err}");
        assert!(NoiseModel {
            dropout_prob: 2.0,
            ..Default::default()
        }
        .validate()
        .is_err());
    }
}
