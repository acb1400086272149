//! A small seeded random generator (xoshiro256**), so the same seed gives the same bytes out.

/// Seeded pseudo-random generator; deterministic across platforms.
#[derive(Clone, Debug)]
pub struct Rng {
    s: [u64; 4],
}

impl Rng {
    /// A generator from a 64-bit seed (expanded with SplitMix64).
    pub fn new(seed: u64) -> Self {
        let mut z = seed;
        let mut next = || {
            z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut x = z;
            x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            x ^ (x >> 31)
        };
        Rng {
            s: [next(), next(), next(), next()],
        }
    }

    /// An independent stream derived from this seed and a label (e.g. a scene or view index).
    pub fn fork(&self, label: u64) -> Self {
        Rng::new(self.s[0] ^ label.wrapping_mul(0xD6E8_FEB8_6659_FD93) ^ self.s[3].rotate_left(17))
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let result = self.s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1).
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [0, 1) as f32.
    pub fn f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / (1u32 << 24) as f32)
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.f32()
    }

    /// Uniform integer in [0, n); `n` must be > 0.
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// Standard normal sample (Box–Muller).
    pub fn normal(&mut self) -> f32 {
        let u1 = self.f64().max(1e-300);
        let u2 = self.f64();
        ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
    }

    /// Fisher–Yates shuffle in place.
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            let j = self.below(i + 1);
            v.swap(i, j);
        }
    }

    /// A uniformly random unit quaternion.
    pub fn rotation(&mut self) -> nalgebra::UnitQuaternion<f32> {
        let (u1, u2, u3) = (self.f64(), self.f64(), self.f64());
        let tau = std::f64::consts::TAU;
        let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
        let q = nalgebra::Quaternion::new(
            (b * (tau * u3).cos()) as f32,
            (a * (tau * u2).sin()) as f32,
            (a * (tau * u2).cos()) as f32,
            (b * (tau * u3).sin()) as f32,
        );
        nalgebra::UnitQuaternion::from_quaternion(q)
    }
}

/// Seeded corruptions of a valid input, for the robustness tests of the file parsers (the
/// crate's and `tests/it`'s; not used by the product).
#[doc(hidden)]
pub mod mutate {
    use super::Rng;

    /// Values a corrupted length or count field is overwritten with.
    pub const SIZES: [u64; 4] = [0, 1 << 31, u32::MAX as u64, u64::MAX];

    /// Overwrites `width` (≤ 8) bytes at `at` with `v` little endian (truncated to the width),
    /// as far as they lie inside `b`.
    pub fn put(b: &mut [u8], at: usize, width: usize, v: u64) {
        for (k, byte) in v.to_le_bytes()[..width].iter().enumerate() {
            if let Some(x) = b.get_mut(at + k) {
                *x = *byte;
            }
        }
    }

    /// `count` corrupted copies of `valid`: first every known field (`(offset, width)`) set to
    /// each of [`SIZES`], then random mixes of one to three of: a truncation at a random
    /// length, bit flips, a known field or a random 4/8-byte-aligned word set to one of
    /// [`SIZES`] (or to a random value).
    pub fn mutants<'a>(
        valid: &'a [u8],
        fields: &'a [(usize, usize)],
        seed: u64,
        count: usize,
    ) -> impl Iterator<Item = Vec<u8>> + 'a {
        let fixed: Vec<(usize, usize, u64)> = fields
            .iter()
            .flat_map(|&(at, w)| SIZES.iter().map(move |&v| (at, w, v)))
            .collect();
        let mut rng = Rng::new(seed);
        (0..count).map(move |i| {
            let mut b = valid.to_vec();
            if let Some(&(at, w, v)) = fixed.get(i) {
                put(&mut b, at, w, v);
                return b;
            }
            for _ in 0..1 + rng.below(3) {
                if b.is_empty() {
                    break;
                }
                let value = match rng.below(5) {
                    4 => rng.next_u64(),
                    k => SIZES[k],
                };
                match rng.below(4) {
                    0 => b.truncate(rng.below(b.len())),
                    1 => {
                        for _ in 0..1 + rng.below(4) {
                            let bit = rng.below(b.len() * 8);
                            b[bit / 8] ^= 1 << (bit % 8);
                        }
                    }
                    2 if !fields.is_empty() => {
                        let (at, w) = fields[rng.below(fields.len())];
                        put(&mut b, at, w, value);
                    }
                    _ => {
                        let w = if rng.below(2) == 0 { 4 } else { 8 };
                        let at = rng.below(b.len().div_ceil(w)) * w;
                        put(&mut b, at, w, value);
                    }
                }
            }
            b
        })
    }
}

/// Seeded corruptions of valid text files (JSON, TOML, XML, PLY headers), whose sizes and
/// counts are decimal numbers rather than binary fields.
#[doc(hidden)]
pub mod mutate_text {
    use super::Rng;

    /// What a number in a text file is replaced with: the sizes of [`super::mutate::SIZES`] in
    /// decimal, a negative, an overflowing, a fractional and a non-number.
    pub const NUMBERS: [&str; 9] = [
        "0",
        "2147483648",
        "4294967295",
        "18446744073709551615",
        "-1",
        "1e400",
        "0.5",
        "\"x\"",
        "nan",
    ];

    /// Feeds every input of `inputs` to `parse` (which returns its error message, if any),
    /// asserting that none panics and that every error names `file`; prints and returns
    /// (inputs tried, errors) for the test's report line about `what`.
    pub fn exercise(
        what: &str,
        file: &str,
        inputs: impl Iterator<Item = Vec<u8>>,
        mut parse: impl FnMut(&[u8]) -> Option<String>,
    ) -> (usize, usize) {
        let (mut tried, mut errors, mut panics) = (0, 0, 0);
        for b in inputs {
            tried += 1;
            match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| parse(&b))) {
                Ok(Some(e)) => {
                    errors += 1;
                    assert!(e.contains(file), "{what}: an error not naming {file}: {e}");
                }
                Ok(None) => {}
                Err(_) => {
                    panics += 1;
                    eprintln!("{what}: panic on {:?}", String::from_utf8_lossy(&b));
                }
            }
        }
        eprintln!(
            "{what}: {tried} malformed inputs, {errors} errors naming {file}, {panics} panics"
        );
        assert_eq!(panics, 0, "{what}: {panics} of {tried} inputs panicked");
        (tried, errors)
    }

    /// A parser for [`exercise`] that writes each input to `path` and reads it with `read`.
    pub fn through_file<'a, T, E: ToString>(
        path: &'a std::path::Path,
        read: impl Fn(&std::path::Path) -> Result<T, E> + 'a,
    ) -> impl FnMut(&[u8]) -> Option<String> + 'a {
        move |b| {
            std::fs::write(path, b).expect("writing a fuzz input");
            read(path).err().map(|e| e.to_string())
        }
    }

    /// Byte spans of the numbers in `text` outside double-quoted strings.
    pub fn numbers(text: &[u8]) -> Vec<(usize, usize)> {
        let (mut out, mut i, mut quoted) = (vec![], 0, false);
        while i < text.len() {
            let c = text[i];
            if quoted {
                if c == b'\\' {
                    i += 1;
                } else if c == b'"' {
                    quoted = false;
                }
            } else if c == b'"' {
                quoted = true;
            } else if c.is_ascii_digit()
                || (c == b'-' && text.get(i + 1).is_some_and(u8::is_ascii_digit))
            {
                let start = i;
                while i < text.len()
                    && matches!(text[i], b'0'..=b'9' | b'.' | b'e' | b'E' | b'+' | b'-')
                {
                    i += 1;
                }
                out.push((start, i));
                continue;
            }
            i += 1;
        }
        out
    }

    /// `count` corrupted copies of `valid`: first each number replaced by each of [`NUMBERS`]
    /// (as far as `count` reaches, spread over the numbers), then mixes of one to three number
    /// replacements, and byte-level mutants ([`super::mutate::mutants`]: truncations, bit
    /// flips, words set to the sizes).
    pub fn mutants<'a>(
        valid: &'a [u8],
        seed: u64,
        count: usize,
    ) -> impl Iterator<Item = Vec<u8>> + 'a {
        let spans = numbers(valid);
        let fixed = (spans.len() * NUMBERS.len()).min(count / 3);
        let mut rng = Rng::new(seed);
        let mut bytes = super::mutate::mutants(valid, &[], seed ^ 0x7e47, count);
        (0..count).map(move |i| {
            let replace = |b: &[u8], picks: &[(usize, &str)]| {
                let mut picks = picks.to_vec();
                picks.sort_by_key(|p| std::cmp::Reverse(spans[p.0].0));
                picks.dedup_by_key(|p| p.0);
                let mut out = b.to_vec();
                for (k, v) in picks {
                    let (s, e) = spans[k];
                    out.splice(s..e, v.bytes());
                }
                out
            };
            let m = bytes.next().unwrap_or_default();
            if spans.is_empty() {
                return m;
            }
            if i < fixed {
                // Spread over the numbers: number i mod n, replacement i / n.
                let (k, v) = (i % spans.len(), (i / spans.len()) % NUMBERS.len());
                return replace(valid, &[(k, NUMBERS[v])]);
            }
            match rng.below(2) {
                0 => {
                    let picks: Vec<(usize, &str)> = (0..1 + rng.below(3))
                        .map(|_| (rng.below(spans.len()), NUMBERS[rng.below(NUMBERS.len())]))
                        .collect();
                    replace(valid, &picks)
                }
                _ => m,
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_and_uniform() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        let mut r = Rng::new(1);
        let n = 20000;
        let mean: f32 = (0..n).map(|_| r.f32()).sum::<f32>() / n as f32;
        assert!((mean - 0.5).abs() < 0.01, "mean {mean}");
        let var: f32 = (0..n).map(|_| r.normal().powi(2)).sum::<f32>() / n as f32;
        assert!((var - 1.0).abs() < 0.05, "var {var}");
        assert!((0..1000).all(|_| r.below(3) < 3));
    }
}
