//! The classifier architectures behind one type: their configuration ([`ModelSpec`], stored in
//! model files), the burn module ([`Net`]) and the conversion of crops into network input.

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::gpd::{Gpd, GpdConfig, CHANNELS};
use super::pointnet::{PointNet, PointNetConfig};
use super::pointnet2::{PointNet2, PointNet2Config};
use crate::{Error, Result};

/// Half of the gripper's 7 cm maximum opening: crops are divided by it, so the closing region
/// spans about ±1 along the closing axis.
pub const DEFAULT_INPUT_SCALE: f32 = 1.0 / 0.035;

/// The most points, centroid-group members or image pixels a spec may ask for per crop (the
/// paper's crops: 1024 points): what the planner and the input conversion allocate per crop
/// follows from them, and a model file's header must not ask for more than memory allows.
pub const MAX_CROP: usize = 1 << 16;

/// Which network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Arch {
    /// PointNet on the raw crop.
    PointNet,
    /// PointNet++ (single-scale grouping, small).
    PointNet2,
    /// GPD's 12-channel image CNN.
    Gpd,
}

impl Arch {
    /// The name used on the command line and in model files.
    pub fn name(self) -> &'static str {
        match self {
            Arch::PointNet => "pointnet",
            Arch::PointNet2 => "pointnet2",
            Arch::Gpd => "gpd",
        }
    }
}

impl std::fmt::Display for Arch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Arch {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "pointnet" => Ok(Arch::PointNet),
            "pointnet2" | "pointnet++" => Ok(Arch::PointNet2),
            "gpd" => Ok(Arch::Gpd),
            _ => Err(Error::invalid(
                "model",
                format!("unknown architecture {s:?} (expected pointnet, pointnet2 or gpd)"),
            )),
        }
    }
}

/// Architecture-specific configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ArchConfig {
    /// PointNet widths.
    PointNet(PointNetConfig),
    /// PointNet++ sizes.
    PointNet2(PointNet2Config),
    /// GPD image and CNN sizes.
    Gpd(GpdConfig),
}

/// Everything needed to rebuild a network: architecture, widths and input convention.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    /// Architecture and widths.
    pub arch: ArchConfig,
    /// Points per crop the network expects.
    pub num_points: usize,
    /// Factor applied to grasp-frame coordinates (metres) before the network.
    pub input_scale: f32,
}

impl ModelSpec {
    /// A PointNet spec with the paper's crop size and default scaling.
    pub fn pointnet(cfg: PointNetConfig) -> Self {
        ModelSpec {
            arch: ArchConfig::PointNet(cfg),
            num_points: super::NUM_POINTS,
            input_scale: DEFAULT_INPUT_SCALE,
        }
    }

    /// A spec of `arch` with the paper's crop size and default scaling.
    pub fn new(arch: ArchConfig) -> Self {
        ModelSpec {
            arch,
            num_points: super::NUM_POINTS,
            input_scale: DEFAULT_INPUT_SCALE,
        }
    }

    /// The spec of `arch` at a width preset: `paper`, `cpu` or `tiny`; `tnet` adds PointNet's
    /// input transform.
    pub fn preset(arch: Arch, preset: &str, tnet: bool) -> Result<Self> {
        let bad = || {
            Error::invalid(
                "preset",
                format!("unknown preset {preset:?} (expected paper, cpu or tiny)"),
            )
        };
        if tnet && arch != Arch::PointNet {
            return Err(Error::invalid(
                "--tnet",
                format!("only PointNet has a T-Net, not {arch}"),
            ));
        }
        Ok(match arch {
            Arch::PointNet => {
                let mut c = match preset {
                    "paper" => PointNetConfig::paper(),
                    "cpu" => PointNetConfig::cpu(),
                    "tiny" => PointNetConfig::tiny(),
                    _ => return Err(bad()),
                };
                c.tnet = tnet;
                ModelSpec::pointnet(c)
            }
            Arch::PointNet2 => ModelSpec::new(ArchConfig::PointNet2(match preset {
                "paper" => PointNet2Config::paper(),
                "cpu" => PointNet2Config::cpu(),
                "tiny" => PointNet2Config::tiny(),
                _ => return Err(bad()),
            })),
            Arch::Gpd => ModelSpec::new(ArchConfig::Gpd(match preset {
                "paper" => GpdConfig::paper(),
                "cpu" => GpdConfig::cpu(),
                "tiny" => GpdConfig::tiny(),
                _ => return Err(bad()),
            })),
        })
    }

    /// The architecture.
    pub fn arch(&self) -> Arch {
        match self.arch {
            ArchConfig::PointNet(_) => Arch::PointNet,
            ArchConfig::PointNet2(_) => Arch::PointNet2,
            ArchConfig::Gpd(_) => Arch::Gpd,
        }
    }

    /// Rejects inconsistent widths or sizes.
    pub fn check(&self) -> Result<()> {
        if self.num_points == 0 || !(self.input_scale.is_finite() && self.input_scale > 0.0) {
            return Err(Error::invalid(
                "model spec",
                format!(
                    "num_points {} / input_scale {}",
                    self.num_points, self.input_scale
                ),
            ));
        }
        match &self.arch {
            ArchConfig::PointNet(c) => c.check()?,
            ArchConfig::PointNet2(c) => c.check()?,
            ArchConfig::Gpd(c) => c.check()?,
        }
        let arch_sizes = match &self.arch {
            ArchConfig::PointNet2(c) => Some((
                "centroids × group_size",
                c.centroids.checked_mul(c.group_size),
            )),
            ArchConfig::Gpd(c) => Some(("image pixels", c.image.checked_mul(c.image))),
            ArchConfig::PointNet(_) => None,
        };
        let sizes = [("num_points", Some(self.num_points))]
            .into_iter()
            .chain(arch_sizes);
        for (what, n) in sizes {
            if n.is_none_or(|n| n > MAX_CROP) {
                let n = n.map_or("over 2^64".to_string(), |n| n.to_string());
                return Err(Error::invalid(
                    "model spec",
                    format!("{what} {n} is over the {MAX_CROP} per crop this build allows"),
                ));
            }
        }
        Ok(())
    }

    /// A lower bound on the network's weights (the products of consecutive layer widths); `None`
    /// when it overflows.
    pub fn min_weights(&self) -> Option<u64> {
        // Σ a·b over consecutive widths of a chain of dense (or, ×25, 5×5 conv) layers.
        fn chain(widths: &[usize]) -> Option<u64> {
            widths.windows(2).try_fold(0u64, |sum, w| {
                sum.checked_add((w[0] as u64).checked_mul(w[1] as u64)?)
            })
        }
        let cat = |parts: &[&[usize]]| parts.concat();
        match &self.arch {
            ArchConfig::PointNet(c) => chain(&cat(&[&[3], &c.point_mlp, &c.head, &[2]])),
            ArchConfig::PointNet2(c) => {
                let c1 = c.local_mlp.last().copied().unwrap_or(0);
                chain(&cat(&[&[3], &c.local_mlp]))?.checked_add(chain(&cat(&[
                    &[c1.saturating_add(3)],
                    &c.global_mlp,
                    &c.head,
                    &[2],
                ]))?)
            }
            ArchConfig::Gpd(c) => {
                let side = c.final_side() as u64;
                let fc_in = (c.conv[1] as u64).checked_mul(side.checked_mul(side)?)?;
                chain(&[CHANNELS, c.conv[0], c.conv[1]])?
                    .checked_mul(25)?
                    .checked_add(fc_in.checked_mul(c.fc as u64)?)?
                    .checked_add((c.fc as u64).checked_mul(2)?)
            }
        }
    }

    /// Whether the network reads surface normals.
    pub fn needs_normals(&self) -> bool {
        matches!(self.arch, ArchConfig::Gpd(_))
    }
}

/// A network's input for one batch.
#[derive(Clone, Debug)]
#[allow(clippy::large_enum_variant)]
pub enum Input {
    /// Scaled points `[B, N, 3]`.
    Points(Tensor<3>),
    /// PointNet++ groups: local coordinates `[B·S·K, 3]`, centroids `[B·S, 3]`.
    Groups(Tensor<2>, Tensor<2>),
    /// GPD images `[B, 12, S, S]`.
    Images(Tensor<4>),
}

/// The classifier network (a burn module) of any architecture.
#[derive(Module, Debug)]
#[allow(clippy::large_enum_variant)]
pub enum Net {
    /// PointNet.
    PointNet(PointNet),
    /// PointNet++.
    PointNet2(PointNet2),
    /// GPD.
    Gpd(Gpd),
}

impl Net {
    /// A freshly initialised network for `spec` (weights from `seed`) on `device`.
    pub fn new(spec: &ModelSpec, seed: u64, device: &Device) -> Self {
        match &spec.arch {
            ArchConfig::PointNet(c) => Net::PointNet(PointNet::new(c, seed, device)),
            ArchConfig::PointNet2(c) => Net::PointNet2(PointNet2::new(c, seed, device)),
            ArchConfig::Gpd(c) => Net::Gpd(Gpd::new(c, seed, device)),
        }
    }

    /// Logits `[B, 2]` (class 1 = good grasp).
    pub fn forward(&self, input: Input) -> Tensor<2> {
        match (self, input) {
            (Net::PointNet(m), Input::Points(x)) => m.forward(x),
            (Net::PointNet2(m), Input::Groups(l, c)) => m.forward(l, c),
            (Net::Gpd(m), Input::Images(x)) => m.forward(x),
            (net, input) => panic!(
                "{} network given {} input",
                net.arch(),
                match input {
                    Input::Points(_) => "point",
                    Input::Groups(..) => "grouped",
                    Input::Images(_) => "image",
                }
            ),
        }
    }

    /// The architecture.
    pub fn arch(&self) -> Arch {
        match self {
            Net::PointNet(_) => Arch::PointNet,
            Net::PointNet2(_) => Arch::PointNet2,
            Net::Gpd(_) => Arch::Gpd,
        }
    }
}

/// Turns `b` crops (points back to back, `spec.num_points` each, grasp frame, metres) into the
/// network input on `device`. `normals` are used by architectures that read them (estimated
/// from the points when `None`).
pub fn featurize(
    spec: &ModelSpec,
    points: &[[f32; 3]],
    normals: Option<&[[f32; 3]]>,
    device: &Device,
) -> Result<Input> {
    let n = spec.num_points;
    if points.is_empty() || !points.len().is_multiple_of(n) {
        return Err(Error::invalid(
            "crops",
            format!(
                "{} points is not a whole number of {n}-point crops",
                points.len()
            ),
        ));
    }
    let b = points.len() / n;
    match &spec.arch {
        ArchConfig::PointNet(_) => {
            let s = spec.input_scale;
            let flat: Vec<f32> = points
                .iter()
                .flat_map(|p| [p[0] * s, p[1] * s, p[2] * s])
                .collect();
            Ok(Input::Points(Tensor::from_data(
                TensorData::new(flat, [b, n, 3]),
                device,
            )))
        }
        ArchConfig::PointNet2(c) => {
            let (local, cent) = super::pointnet2::group(c, points, n, spec.input_scale);
            Ok(Input::Groups(
                Tensor::from_data(
                    TensorData::new(local, [b * c.centroids * c.group_size, 3]),
                    device,
                ),
                Tensor::from_data(TensorData::new(cent, [b * c.centroids, 3]), device),
            ))
        }
        ArchConfig::Gpd(c) => {
            let est;
            let nr = match normals {
                Some(nr) if nr.len() == points.len() => nr,
                Some(nr) => {
                    return Err(Error::invalid(
                        "crops",
                        format!("{} normals for {} points", nr.len(), points.len()),
                    ))
                }
                None => {
                    est = points
                        .chunks_exact(n)
                        .flat_map(super::normals::estimate)
                        .collect::<Vec<_>>();
                    &est[..]
                }
            };
            let img = super::gpd::images(c, points, nr, n);
            Ok(Input::Images(Tensor::from_data(
                TensorData::new(img, [b, CHANNELS, c.image, c.image]),
                device,
            )))
        }
    }
}
