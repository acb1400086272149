//! A reader of OMG CDR, the serialisation of ROS 2 messages: a 4-byte encapsulation header
//! (plain CDR or XCDR2, little or big endian), then fields aligned to their size relative to the
//! end of that header (at most 4 bytes for XCDR2, 8 for plain CDR). Strings are a u32 length
//! that counts the terminating NUL, sequences a u32 element count.

/// Cursor over one CDR-encoded message.
#[derive(Clone, Debug)]
pub struct Cdr<'a> {
    b: &'a [u8],
    p: usize,
    le: bool,
    max_align: usize,
}

impl<'a> Cdr<'a> {
    /// Reads the encapsulation header of `data`.
    pub fn new(data: &'a [u8]) -> Result<Self, String> {
        let h = data
            .get(..4)
            .ok_or_else(|| format!("{} bytes is too short for a CDR message", data.len()))?;
        let (le, max_align) = match (h[0], h[1]) {
            (0x00, 0x00) => (false, 8),
            (0x00, 0x01) => (true, 8),
            (0x00, 0x06) | (0x00, 0x08) | (0x00, 0x0a) => (false, 4),
            (0x00, 0x07) | (0x00, 0x09) | (0x00, 0x0b) => (true, 4),
            (a, b) => return Err(format!("unknown CDR encapsulation {a:02x}{b:02x}")),
        };
        Ok(Cdr {
            b: &data[4..],
            p: 0,
            le,
            max_align,
        })
    }

    /// Bytes not read yet.
    pub fn remaining(&self) -> usize {
        // Alignment padding may have moved the cursor past the end of a cut-off message.
        self.b.len().saturating_sub(self.p)
    }

    fn align(&mut self, n: usize) {
        let n = n.min(self.max_align);
        self.p = self.p.div_ceil(n) * n;
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self
            .p
            .checked_add(n)
            .filter(|&e| e <= self.b.len())
            .ok_or_else(|| {
                format!(
                    "message ends early: {n} bytes wanted at offset {} of {}",
                    self.p,
                    self.b.len()
                )
            })?;
        let s = &self.b[self.p..end];
        self.p = end;
        Ok(s)
    }

    fn fixed<const N: usize>(&mut self) -> Result<[u8; N], String> {
        self.align(N);
        let mut a: [u8; N] = self.take(N)?.try_into().unwrap();
        if !self.le {
            a.reverse();
        }
        Ok(a)
    }

    /// An `uint8` (or `char`, `byte`).
    pub fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }
    /// A `bool`.
    pub fn bool(&mut self) -> Result<bool, String> {
        Ok(self.u8()? != 0)
    }
    /// A `uint32`.
    pub fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.fixed()?))
    }
    /// An `int32`.
    pub fn i32(&mut self) -> Result<i32, String> {
        Ok(i32::from_le_bytes(self.fixed()?))
    }
    /// A `float64`.
    pub fn f64(&mut self) -> Result<f64, String> {
        Ok(f64::from_le_bytes(self.fixed()?))
    }
    /// A sequence length, checked against the bytes left (each element at least `min_size`).
    pub fn seq_len(&mut self, min_size: usize) -> Result<usize, String> {
        let n = self.u32()? as usize;
        if n.saturating_mul(min_size) > self.remaining() {
            return Err(format!(
                "sequence of {n} elements does not fit the {} bytes left",
                self.remaining()
            ));
        }
        Ok(n)
    }
    /// A `string` (the NUL terminator dropped).
    pub fn string(&mut self) -> Result<String, String> {
        let n = self.seq_len(1)?;
        let s = self.take(n)?;
        let s = s.strip_suffix(&[0]).unwrap_or(s);
        String::from_utf8(s.to_vec()).map_err(|_| "string is not UTF-8".to_string())
    }
    /// A `uint8[]` sequence.
    pub fn bytes(&mut self) -> Result<&'a [u8], String> {
        let n = self.seq_len(1)?;
        self.take(n)
    }
    /// A `string[]` sequence.
    pub fn strings(&mut self) -> Result<Vec<String>, String> {
        let n = self.seq_len(4)?;
        (0..n).map(|_| self.string()).collect()
    }
    /// A `float64[]` sequence.
    pub fn f64s(&mut self) -> Result<Vec<f64>, String> {
        let n = self.seq_len(8)?;
        (0..n).map(|_| self.f64()).collect()
    }
    /// A `float64[N]` array.
    pub fn f64_array<const N: usize>(&mut self) -> Result<[f64; N], String> {
        let mut a = [0.0; N];
        for v in &mut a {
            *v = self.f64()?;
        }
        Ok(a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_endianness_and_strings() {
        // LE: u8 1, (pad 3) u32 7, string "ab", (pad to 8) f64 1.5.
        let mut m = vec![
            0, 1, 0, 0, 1, 0, 0, 0, 7, 0, 0, 0, 3, 0, 0, 0, b'a', b'b', 0,
        ];
        m.push(0);
        m.extend_from_slice(&1.5f64.to_le_bytes());
        let mut c = Cdr::new(&m).unwrap();
        assert_eq!(c.u8().unwrap(), 1);
        assert_eq!(c.u32().unwrap(), 7);
        assert_eq!(c.string().unwrap(), "ab");
        assert_eq!(c.f64().unwrap(), 1.5);
        assert_eq!(c.remaining(), 0);
        assert!(c.u8().is_err());
        let be = [0, 0, 0, 0, 0, 0, 0, 9];
        assert_eq!(Cdr::new(&be).unwrap().u32().unwrap(), 9);
        let huge = [0, 1, 0, 0, 255, 255, 255, 255];
        assert!(Cdr::new(&huge).unwrap().f64s().is_err());
        assert!(Cdr::new(&[1, 2]).is_err());
    }
}
