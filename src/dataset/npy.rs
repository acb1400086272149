//! NumPy `.npy` arrays (format 1.0 written; 1.0–3.0 read), little-endian `f4`, `u1`, `u4`, C order.
//!
//! Layout: magic `\x93NUMPY`, major, minor, header length (u16 LE in 1.0, u32 in 2.0/3.0), a
//! Python dict literal `{'descr': '<f4', 'fortran_order': False, 'shape': (N, 1024, 3), }`
//! padded with spaces to a 64-byte boundary and ended by `\n`, then the raw data.

/// Element data of an array.
#[derive(Clone, Debug, PartialEq)]
pub enum NpyData {
    /// `<f4`.
    F32(Vec<f32>),
    /// `|u1`.
    U8(Vec<u8>),
    /// `<u4`.
    U32(Vec<u32>),
}

impl NpyData {
    /// Number of elements.
    pub fn len(&self) -> usize {
        match self {
            NpyData::F32(v) => v.len(),
            NpyData::U8(v) => v.len(),
            NpyData::U32(v) => v.len(),
        }
    }

    /// True without elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// NumPy's `descr` of the element type.
    pub fn descr(&self) -> &'static str {
        match self {
            NpyData::F32(_) => "<f4",
            NpyData::U8(_) => "|u1",
            NpyData::U32(_) => "<u4",
        }
    }
}

/// An n-dimensional array: shape and C-order data.
#[derive(Clone, Debug, PartialEq)]
pub struct NpyArray {
    /// Extent of each axis.
    pub shape: Vec<usize>,
    /// The elements, last axis fastest.
    pub data: NpyData,
}

const MAGIC: &[u8] = b"\x93NUMPY";

impl NpyArray {
    /// An array; `Err` when the shape's product differs from the data length.
    pub fn new(shape: Vec<usize>, data: NpyData) -> Result<Self, String> {
        let n = elements(&shape);
        if n != Some(data.len()) {
            return Err(format!(
                "shape {shape:?} holds {} elements but {} were given",
                n.map_or("over 2^64".to_string(), |n| n.to_string()),
                data.len()
            ));
        }
        Ok(NpyArray { shape, data })
    }

    /// The `.npy` file bytes (format 1.0).
    pub fn to_bytes(&self) -> Vec<u8> {
        let shape = match self.shape.len() {
            1 => format!("({},)", self.shape[0]),
            _ => format!(
                "({})",
                self.shape
                    .iter()
                    .map(|d| d.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
        let mut header = format!(
            "{{'descr': '{}', 'fortran_order': False, 'shape': {shape}, }}",
            self.data.descr()
        );
        let unpadded = MAGIC.len() + 2 + 2 + header.len() + 1;
        header.extend(std::iter::repeat_n(
            ' ',
            unpadded.next_multiple_of(64) - unpadded,
        ));
        header.push('\n');
        let mut out = Vec::with_capacity(MAGIC.len() + 4 + header.len() + self.data.len() * 4);
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&[1, 0]);
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        match &self.data {
            NpyData::F32(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            NpyData::U8(v) => out.extend_from_slice(v),
            NpyData::U32(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
        }
        out
    }

    /// Parses `.npy` bytes; errors say what is wrong (dtype, order, size).
    pub fn from_bytes(b: &[u8]) -> Result<Self, String> {
        if b.len() < 10 || &b[..6] != MAGIC {
            return Err("not a .npy array (bad magic)".into());
        }
        let (major, minor) = (b[6], b[7]);
        let (hlen, start) = match major {
            1 => (u16::from_le_bytes([b[8], b[9]]) as usize, 10),
            2 | 3 if b.len() >= 12 => (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12),
            _ => return Err(format!(".npy format {major}.{minor} is not supported")),
        };
        let header = b
            .get(start..)
            .and_then(|rest| rest.get(..hlen))
            .ok_or("the .npy header runs past the end")?;
        let header = std::str::from_utf8(header).map_err(|_| "the .npy header is not text")?;
        let descr = dict_value(header, "descr").ok_or("the .npy header has no 'descr'")?;
        let descr = descr.trim_matches(|c| c == '\'' || c == '"');
        let fortran = dict_value(header, "fortran_order").ok_or("no 'fortran_order'")?;
        if fortran.trim() != "False" {
            return Err("Fortran-order arrays are not supported".into());
        }
        let shape_s = dict_value(header, "shape").ok_or("the .npy header has no 'shape'")?;
        let shape: Vec<usize> = shape_s
            .trim()
            .trim_start_matches('(')
            .trim_end_matches(')')
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(|s| {
                s.parse::<usize>()
                    .map_err(|_| format!("bad shape {shape_s}"))
            })
            .collect::<Result<_, _>>()?;
        let body = &b[start + hlen..];
        // The data the shape declares must be in the file before anything is allocated for it.
        let need = |size: usize| -> Result<&[u8], String> {
            let bytes = elements(&shape).and_then(|n| n.checked_mul(size));
            bytes.and_then(|n| body.get(..n)).ok_or_else(|| {
                format!(
                    "shape {shape:?} needs {} bytes of data, the file has {}",
                    bytes.map_or("over 2^64".to_string(), |n| n.to_string()),
                    body.len()
                )
            })
        };
        let data = match descr {
            "<f4" | "=f4" => NpyData::F32(
                need(4)?
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
            ),
            ">f4" => NpyData::F32(
                need(4)?
                    .chunks_exact(4)
                    .map(|c| f32::from_be_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
            ),
            "|u1" | "<u1" | "u1" | "|b1" => NpyData::U8(need(1)?.to_vec()),
            "<u4" | "=u4" => NpyData::U32(
                need(4)?
                    .chunks_exact(4)
                    .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
            ),
            ">u4" => NpyData::U32(
                need(4)?
                    .chunks_exact(4)
                    .map(|c| u32::from_be_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
            ),
            other => return Err(format!("dtype '{other}' is not supported (f4, u1, u4)")),
        };
        Ok(NpyArray { shape, data })
    }

    /// The data as f32, or an error naming the actual dtype.
    pub fn as_f32(&self) -> Result<&[f32], String> {
        match &self.data {
            NpyData::F32(v) => Ok(v),
            d => Err(format!("dtype {} where float32 was expected", d.descr())),
        }
    }

    /// The data as u8, or an error naming the actual dtype.
    pub fn as_u8(&self) -> Result<&[u8], String> {
        match &self.data {
            NpyData::U8(v) => Ok(v),
            d => Err(format!("dtype {} where uint8 was expected", d.descr())),
        }
    }

    /// The data as u32, or an error naming the actual dtype.
    pub fn as_u32(&self) -> Result<&[u32], String> {
        match &self.data {
            NpyData::U32(v) => Ok(v),
            d => Err(format!("dtype {} where uint32 was expected", d.descr())),
        }
    }
}

/// The number of elements of `shape`; `None` when it overflows.
fn elements(shape: &[usize]) -> Option<usize> {
    shape.iter().try_fold(1usize, |n, &d| n.checked_mul(d))
}

/// The text of `'key': VALUE` in a Python dict literal (a tuple value kept whole).
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pat_a = format!("'{key}'");
    let pat_b = format!("\"{key}\"");
    let at = header.find(&pat_a).or_else(|| header.find(&pat_b))?;
    let rest = header[at + key.len() + 2..]
        .trim_start()
        .strip_prefix(':')?
        .trim_start();
    let end = if rest.starts_with('(') {
        rest.find(')')? + 1
    } else {
        rest.find([',', '}']).unwrap_or(rest.len())
    };
    Some(&rest[..end])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_header_alignment() {
        let arrays = [
            NpyArray::new(
                vec![2, 3],
                NpyData::F32(vec![1.0, -2.5, 3.0, f32::INFINITY, 0.0, 1e-7]),
            ),
            NpyArray::new(vec![4], NpyData::U8(vec![0, 1, 1, 0])),
            NpyArray::new(vec![0, 1024, 3], NpyData::F32(vec![])),
            NpyArray::new(vec![3], NpyData::U32(vec![7, 0, u32::MAX])),
        ];
        for a in arrays {
            let a = a.unwrap();
            let b = a.to_bytes();
            let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
            assert_eq!((10 + hlen) % 64, 0);
            assert_eq!(b[9 + hlen], b'\n');
            assert_eq!(NpyArray::from_bytes(&b).unwrap(), a);
        }
        let one = NpyArray::new(vec![4], NpyData::U8(vec![0; 4])).unwrap();
        let text = String::from_utf8_lossy(&one.to_bytes()).into_owned();
        assert!(text.contains("'shape': (4,)"), "{text}");
    }

    #[test]
    fn reads_numpy_style_headers_and_rejects_the_rest() {
        // As numpy 2 writes it: version 1.0, spaces, `(3,)`.
        let mut b = MAGIC.to_vec();
        let h = "{'descr': '<u4', 'fortran_order': False, 'shape': (3,), }";
        let pad = (10 + h.len() + 1).next_multiple_of(64) - (10 + h.len() + 1);
        let h = format!("{h}{}\n", " ".repeat(pad));
        b.extend_from_slice(&[1, 0]);
        b.extend_from_slice(&(h.len() as u16).to_le_bytes());
        b.extend_from_slice(h.as_bytes());
        for v in [5u32, 6, 7] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        let a = NpyArray::from_bytes(&b).unwrap();
        assert_eq!(a.shape, vec![3]);
        assert_eq!(a.as_u32().unwrap(), &[5, 6, 7]);
        assert!(a.as_f32().unwrap_err().contains("<u4"));
        let swap = |from: &[u8], to: &[u8]| {
            let mut c = b.clone();
            let at = c.windows(from.len()).position(|w| w == from).unwrap();
            c[at..at + to.len()].copy_from_slice(to);
            c
        };
        assert!(NpyArray::from_bytes(&swap(b"False", b"True ")).is_err());
        let e = NpyArray::from_bytes(&swap(b"<u4", b"<f8")).unwrap_err();
        assert!(e.contains("<f8"), "{e}");
        assert!(NpyArray::from_bytes(&b[..b.len() - 1])
            .unwrap_err()
            .contains("bytes"));
        assert!(NpyArray::from_bytes(b"hello world").is_err());
        assert!(NpyArray::new(vec![2, 2], NpyData::U8(vec![1])).is_err());
    }

    /// Seeded corruptions of valid arrays (format 1.0 and 2.0): truncations, bit flips, the
    /// header length and random aligned words set to 0, 2^31, 2^32−1, 2^64−1, and shapes whose
    /// element count is huge or overflows: every parse is Ok or Err, none panics or allocates
    /// what the bytes do not hold.
    #[test]
    fn mutated_arrays_are_errors_not_panics() {
        use crate::rng::mutate::mutants;
        let a = NpyArray::new(
            vec![2, 3, 4],
            NpyData::F32((0..24).map(|i| i as f32).collect()),
        )
        .unwrap();
        let v1 = a.to_bytes();
        // 2.0: a u32 header length.
        let mut v2 = v1[..8].to_vec();
        v2[6] = 2;
        let hlen = u16::from_le_bytes([v1[8], v1[9]]) as u32;
        v2.extend_from_slice(&hlen.to_le_bytes());
        v2.extend_from_slice(&v1[10..]);
        assert_eq!(NpyArray::from_bytes(&v2).unwrap(), a);
        let (mut tried, mut errors) = (0, 0);
        for (valid, field) in [(&v1, (8, 2)), (&v2, (8, 4))] {
            for m in mutants(valid, &[field], 19, 10_000) {
                tried += 1;
                errors += NpyArray::from_bytes(&m).is_err() as usize;
            }
        }
        let at = v1.windows(9).position(|w| w == b"(2, 3, 4)").unwrap();
        for shape in [
            "(1099511627776,)",
            "(18446744073709551615,)",
            "(4294967296, 4294967296)",
            "(4611686018427387904, 2)",
            "(2147483648, 3)",
        ] {
            let b = [&v1[..at], shape.as_bytes(), &v1[at + 9..]].concat();
            let t = std::time::Instant::now();
            let e = NpyArray::from_bytes(&b).unwrap_err();
            assert!(e.contains("bytes of data"), "{shape}: {e}");
            assert!(t.elapsed().as_secs_f32() < 1.0, "{shape}");
            tried += 1;
            errors += 1;
        }
        eprintln!("npy: {tried} malformed inputs, {errors} errors, 0 panics");
    }
}
