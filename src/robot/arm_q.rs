//! [`ArmQ`]: the arm's joint positions as a fixed-capacity vector of 6 or 7 values, `Copy` and
//! allocation-free like the array it replaced, its length the model's joint count.

use std::fmt;
use std::ops::{Deref, DerefMut};

/// Most arm joints a model may have (a redundant 7-DOF arm).
pub const MAX_DOF: usize = 7;
/// Fewest arm joints a model may have (a 6-DOF arm reaches any pose in its workspace).
pub const MIN_DOF: usize = 6;

/// Arm joint positions in radians, in chain order (joint1 first): one value per arm joint of
/// the model (6 or 7). Reads and writes as a slice (`q[i]`, `q.iter()`, `&q[..]`).
#[derive(Clone, Copy, Default)]
pub struct ArmQ {
    v: [f32; MAX_DOF],
    n: u8,
}

impl ArmQ {
    /// `n` zeros (`n` at most [`MAX_DOF`]).
    pub fn zeros(n: usize) -> Self {
        assert!(n <= MAX_DOF, "{n} arm joints, at most {MAX_DOF}");
        ArmQ {
            v: [0.0; MAX_DOF],
            n: n as u8,
        }
    }

    /// `n` values `f(0) … f(n − 1)`.
    pub fn from_fn(n: usize, mut f: impl FnMut(usize) -> f32) -> Self {
        let mut q = ArmQ::zeros(n);
        for i in 0..n {
            q.v[i] = f(i);
        }
        q
    }

    /// A copy of `q`, or `None` when it has more than [`MAX_DOF`] values.
    pub fn from_slice(q: &[f32]) -> Option<Self> {
        (q.len() <= MAX_DOF).then(|| ArmQ::from_fn(q.len(), |i| q[i]))
    }

    /// Each value mapped through `f`.
    pub fn map(&self, mut f: impl FnMut(f32) -> f32) -> Self {
        ArmQ::from_fn(self.len(), |i| f(self[i]))
    }
}

impl Deref for ArmQ {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        &self.v[..self.n as usize]
    }
}

impl DerefMut for ArmQ {
    fn deref_mut(&mut self) -> &mut [f32] {
        &mut self.v[..self.n as usize]
    }
}

impl<const N: usize> From<[f32; N]> for ArmQ {
    fn from(q: [f32; N]) -> Self {
        ArmQ::from_fn(N, |i| q[i])
    }
}

impl PartialEq for ArmQ {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

impl<const N: usize> PartialEq<[f32; N]> for ArmQ {
    fn eq(&self, other: &[f32; N]) -> bool {
        **self == other[..]
    }
}

impl fmt::Debug for ArmQ {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(&**self, f)
    }
}

impl serde::Serialize for ArmQ {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        (**self).serialize(s)
    }
}

impl<'a> IntoIterator for &'a ArmQ {
    type Item = &'a f32;
    type IntoIter = std::slice::Iter<'a, f32>;
    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_as_a_slice_of_its_length() {
        let mut q = ArmQ::from([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(q.len(), 6);
        q[5] = 7.0;
        assert_eq!(q, [1.0, 2.0, 3.0, 4.0, 5.0, 7.0]);
        assert_ne!(q, ArmQ::zeros(6));
        assert_ne!(ArmQ::zeros(6), ArmQ::zeros(7));
        assert_eq!(format!("{:?}", ArmQ::zeros(2)), "[0.0, 0.0]");
        assert_eq!(q.map(|v| -v)[0], -1.0);
        assert!(ArmQ::from_slice(&[0.0; 8]).is_none());
        assert_eq!(ArmQ::from_slice(&q).unwrap(), q);
        assert_eq!(
            serde_json::to_string(&q.map(|_| 0.5)).unwrap(),
            "[0.5,0.5,0.5,0.5,0.5,0.5]"
        );
    }
}
