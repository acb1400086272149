//! NumPy `.npz` archives: a ZIP of `.npy` members, *stored* (uncompressed) as `numpy.savez`
//! writes them. Written without ZIP64 (a member or archive over 4 GiB is an error) and with a
//! fixed timestamp, so the same arrays give the same bytes; read with or without ZIP64 records
//! (numpy's own files carry them), stored members only.

use super::npy::NpyArray;

const LOCAL: u32 = 0x0403_4b50;
const CENTRAL: u32 = 0x0201_4b50;
const END: u32 = 0x0605_4b50;
const END64: u32 = 0x0606_4b50;
const END64_LOCATOR: u32 = 0x0706_4b50;
/// 1980-01-01 00:00 in MS-DOS date format (the earliest ZIP date): a fixed timestamp.
const DOS_DATE: u16 = (1 << 5) | 1;

/// CRC-32 (IEEE 802.3, as ZIP uses): `crc32fast` (SIMD).
pub fn crc32(data: &[u8]) -> u32 {
    crc32fast::hash(data)
}

fn u16le(out: &mut Vec<u8>, v: u16) {
    out.extend_from_slice(&v.to_le_bytes());
}
fn u32le(out: &mut Vec<u8>, v: u32) {
    out.extend_from_slice(&v.to_le_bytes());
}

/// The bytes of an `.npz` holding `arrays` as `NAME.npy` members, in the given order.
pub fn write_npz(arrays: &[(&str, &NpyArray)]) -> Result<Vec<u8>, String> {
    let members: Vec<(String, Vec<u8>)> = arrays
        .iter()
        .map(|(name, a)| (format!("{name}.npy"), a.to_bytes()))
        .collect();
    write_stored(&members)
}

/// The bytes of a ZIP archive of `members` (file name, contents), stored, in the given order.
pub(crate) fn write_stored(members: &[(String, Vec<u8>)]) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    let mut central = Vec::new();
    let big = |v: usize, what: &str| -> Result<u32, String> {
        u32::try_from(v).map_err(|_| format!("{what} of {v} bytes needs ZIP64 (over 4 GiB)"))
    };
    for (file, data) in members {
        let crc = crc32(data);
        let size = big(data.len(), file)?;
        let offset = big(out.len(), "archive")?;
        for (sig, buf) in [(LOCAL, &mut out), (CENTRAL, &mut central)] {
            u32le(buf, sig);
            if sig == CENTRAL {
                u16le(buf, 20); // made by: MS-DOS, 2.0
            }
            u16le(buf, 20); // needed: 2.0
            u16le(buf, 0); // flags
            u16le(buf, 0); // method: stored
            u16le(buf, 0); // time
            u16le(buf, DOS_DATE);
            u32le(buf, crc);
            u32le(buf, size);
            u32le(buf, size);
            u16le(buf, file.len() as u16);
            u16le(buf, 0); // extra
            if sig == CENTRAL {
                u16le(buf, 0); // comment
                u16le(buf, 0); // disk
                u16le(buf, 0); // internal attributes
                u32le(buf, 0); // external attributes
                u32le(buf, offset);
            }
            buf.extend_from_slice(file.as_bytes());
        }
        out.extend_from_slice(data);
    }
    let cd_offset = big(out.len(), "archive")?;
    let cd_size = big(central.len(), "central directory")?;
    out.extend_from_slice(&central);
    let n = u16::try_from(members.len()).map_err(|_| "more than 65535 members".to_string())?;
    u32le(&mut out, END);
    u16le(&mut out, 0);
    u16le(&mut out, 0);
    u16le(&mut out, n);
    u16le(&mut out, n);
    u32le(&mut out, cd_size);
    u32le(&mut out, cd_offset);
    u16le(&mut out, 0);
    Ok(out)
}

/// `n` bytes of `b` at `at` (offsets come from the file: the end is computed checked).
fn field(b: &[u8], at: usize, n: usize) -> Result<&[u8], String> {
    at.checked_add(n)
        .and_then(|end| b.get(at..end))
        .ok_or_else(|| "the archive is truncated".to_string())
}
fn rd16(b: &[u8], at: usize) -> Result<u16, String> {
    field(b, at, 2).map(|s| u16::from_le_bytes([s[0], s[1]]))
}
fn rd32(b: &[u8], at: usize) -> Result<u32, String> {
    field(b, at, 4).map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
}
fn rd64(b: &[u8], at: usize) -> Result<u64, String> {
    field(b, at, 8).map(|s| u64::from_le_bytes(s.try_into().expect("8 bytes")))
}
/// An offset or size read from the archive, as an index (too large ones cannot be in it).
fn index(v: u64) -> usize {
    usize::try_from(v).unwrap_or(usize::MAX)
}

/// The members of an `.npz` (name without `.npy`, array), in archive order.
pub fn read_npz(b: &[u8]) -> Result<Vec<(String, NpyArray)>, String> {
    // End of central directory: the last END signature (a comment may follow it).
    let lowest = b.len().saturating_sub(22 + 65535);
    let eocd = (lowest..=b.len().saturating_sub(22))
        .rev()
        .find(|&i| rd32(b, i).ok() == Some(END))
        .ok_or("not a ZIP archive (no end-of-central-directory record)")?;
    let mut entries = rd16(b, eocd + 10)? as u64;
    let mut cd_offset = rd32(b, eocd + 16)? as u64;
    if (entries == 0xFFFF || cd_offset == 0xFFFF_FFFF)
        && eocd >= 20
        && rd32(b, eocd - 20)? == END64_LOCATOR
    {
        let at = index(rd64(b, eocd - 20 + 8)?);
        if rd32(b, at)? != END64 {
            return Err("bad ZIP64 end-of-central-directory record".into());
        }
        entries = rd64(b, at + 32)?;
        cd_offset = rd64(b, at + 48)?;
    }
    let mut at = index(cd_offset);
    let mut out = Vec::new();
    // Members of a ZIP do not overlap: central entries pointing at one member many times
    // would parse (and allocate) it once each.
    let mut member_bytes = 0usize;
    for _ in 0..entries {
        if rd32(b, at)? != CENTRAL {
            return Err("bad central directory entry".into());
        }
        let flags = rd16(b, at + 8)?;
        let method = rd16(b, at + 10)?;
        let crc = rd32(b, at + 16)?;
        let mut csize = rd32(b, at + 20)? as u64;
        let mut usize_ = rd32(b, at + 24)? as u64;
        let nlen = rd16(b, at + 28)? as usize;
        let elen = rd16(b, at + 30)? as usize;
        let clen = rd16(b, at + 32)? as usize;
        let mut local = rd32(b, at + 42)? as u64;
        let name = field(b, at + 46, nlen)?;
        let name = String::from_utf8_lossy(name).into_owned();
        // ZIP64 extra field: the 0xFFFFFFFF fields, in the order usize, csize, offset.
        let mut e = at + 46 + nlen;
        let e_end = e + elen;
        while e + 4 <= e_end {
            let (id, len) = (rd16(b, e)?, rd16(b, e + 2)? as usize);
            if id == 1 {
                let mut f = e + 4;
                for v in [&mut usize_, &mut csize, &mut local] {
                    if *v == 0xFFFF_FFFF && f + 8 <= e + 4 + len {
                        *v = rd64(b, f)?;
                        f += 8;
                    }
                }
            }
            e += 4 + len;
        }
        at = e_end + clen;
        if flags & 1 != 0 {
            return Err(format!("{name}: encrypted members are not supported"));
        }
        if method != 0 {
            return Err(format!(
                "{name}: compressed (ZIP method {method}); only stored archives (numpy.savez, not \
                 savez_compressed) are supported"
            ));
        }
        if csize != usize_ {
            return Err(format!("{name}: stored member with differing sizes"));
        }
        let l = index(local);
        if rd32(b, l)? != LOCAL {
            return Err(format!("{name}: bad local header"));
        }
        let start = l + 30 + rd16(b, l + 26)? as usize + rd16(b, l + 28)? as usize;
        let data = field(b, start, index(csize))
            .map_err(|_| format!("{name}: the archive is truncated"))?;
        member_bytes += data.len();
        if member_bytes > b.len() {
            return Err(format!(
                "{name}: members overlap (their sizes add up past the archive's end)"
            ));
        }
        if crc32(data) != crc {
            return Err(format!("{name}: CRC mismatch (corrupt archive)"));
        }
        let array = NpyArray::from_bytes(data).map_err(|m| format!("{name}: {m}"))?;
        out.push((
            name.strip_suffix(".npy").unwrap_or(&name).to_string(),
            array,
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::npy::NpyData;

    #[test]
    fn crc_of_known_strings() {
        assert_eq!(crc32(b""), 0);
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(
            crc32(b"The quick brown fox jumps over the lazy dog"),
            0x414F_A339
        );
    }

    #[test]
    fn round_trip_and_corruption() {
        let a = NpyArray::new(vec![2, 2], NpyData::F32(vec![1.0, 2.0, 3.0, 4.0])).unwrap();
        let l = NpyArray::new(vec![2], NpyData::U8(vec![1, 0])).unwrap();
        let bytes = write_npz(&[("points", &a), ("label", &l)]).unwrap();
        assert_eq!(bytes, write_npz(&[("points", &a), ("label", &l)]).unwrap());
        let back = read_npz(&bytes).unwrap();
        assert_eq!(
            back,
            vec![("points".to_string(), a), ("label".to_string(), l)]
        );
        let mut bad = bytes.clone();
        bad[120] ^= 0xff;
        assert!(read_npz(&bad).unwrap_err().contains("CRC"));
        assert!(read_npz(&bytes[..bytes.len() - 30]).is_err());
        assert!(read_npz(b"PK not really").is_err());
        // A deflated member is refused with a hint.
        let mut deflated = bytes.clone();
        let cd = u32::from_le_bytes(bytes[bytes.len() - 6..bytes.len() - 2].try_into().unwrap());
        deflated[cd as usize + 10] = 8;
        assert!(read_npz(&deflated)
            .unwrap_err()
            .contains("savez_compressed"));
    }

    /// `bytes` (an archive from [`write_npz`]) rewritten with ZIP64 records: each central
    /// entry's sizes and offset in a ZIP64 extra field, a ZIP64 end record and its locator.
    fn zip64(bytes: &[u8]) -> Vec<u8> {
        let eocd = bytes.len() - 22;
        let n = rd16(bytes, eocd + 10).unwrap() as usize;
        let cd = rd32(bytes, eocd + 16).unwrap() as usize;
        let mut out = bytes[..cd].to_vec();
        let mut at = cd;
        for _ in 0..n {
            let nlen = rd16(bytes, at + 28).unwrap() as usize;
            let mut e = bytes[at..at + 46 + nlen].to_vec();
            let extra: Vec<u8> = [1u16.to_le_bytes(), 24u16.to_le_bytes()]
                .concat()
                .into_iter()
                .chain(
                    [24, 20, 42]
                        .iter()
                        .flat_map(|&f| (rd32(bytes, at + f).unwrap() as u64).to_le_bytes()),
                )
                .collect();
            for f in [20, 24, 42] {
                e[f..f + 4].copy_from_slice(&u32::MAX.to_le_bytes());
            }
            e[30..32].copy_from_slice(&(extra.len() as u16).to_le_bytes());
            e.extend_from_slice(&extra);
            out.extend_from_slice(&e);
            at += 46 + nlen;
        }
        let end64 = out.len() as u64;
        let cd_size = end64 - cd as u64;
        u32le(&mut out, END64);
        out.extend_from_slice(&44u64.to_le_bytes());
        u16le(&mut out, 45);
        u16le(&mut out, 45);
        u32le(&mut out, 0);
        u32le(&mut out, 0);
        for v in [n as u64, n as u64, cd_size, cd as u64] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        u32le(&mut out, END64_LOCATOR);
        u32le(&mut out, 0);
        out.extend_from_slice(&end64.to_le_bytes());
        u32le(&mut out, 1);
        u32le(&mut out, END);
        u32le(&mut out, 0);
        for _ in 0..2 {
            u16le(&mut out, 0xFFFF);
        }
        for _ in 0..2 {
            u32le(&mut out, u32::MAX);
        }
        u16le(&mut out, 0);
        out
    }

    /// The offsets and widths of the size, count and offset fields of an archive: the end
    /// records, each central entry, each local header.
    fn size_fields(b: &[u8]) -> Vec<(usize, usize)> {
        let eocd = b.len() - 22;
        let mut f = vec![(eocd + 10, 2), (eocd + 12, 4), (eocd + 16, 4)];
        let (mut n, mut at) = (
            rd16(b, eocd + 10).unwrap() as u64,
            rd32(b, eocd + 16).unwrap() as u64,
        );
        if n == 0xFFFF {
            let end64 = rd64(b, eocd - 12).unwrap() as usize;
            f.extend([
                (eocd - 12, 8),
                (end64 + 32, 8),
                (end64 + 40, 8),
                (end64 + 48, 8),
            ]);
            (n, at) = (rd64(b, end64 + 32).unwrap(), rd64(b, end64 + 48).unwrap());
        }
        let mut at = at as usize;
        for _ in 0..n {
            let (nlen, elen) = (
                rd16(b, at + 28).unwrap() as usize,
                rd16(b, at + 30).unwrap() as usize,
            );
            f.extend([
                (at + 20, 4),
                (at + 24, 4),
                (at + 28, 2),
                (at + 30, 2),
                (at + 42, 4),
            ]);
            let e = at + 46 + nlen;
            if elen > 0 {
                f.extend([(e + 2, 2), (e + 4, 8), (e + 12, 8), (e + 20, 8)]);
            }
            let local = match elen {
                0 => rd32(b, at + 42).unwrap() as usize,
                _ => rd64(b, e + 20).unwrap() as usize,
            };
            f.extend([
                (local + 18, 4),
                (local + 22, 4),
                (local + 26, 2),
                (local + 28, 2),
            ]);
            at = e + elen + rd16(b, at + 32).unwrap() as usize;
        }
        f
    }

    /// Seeded corruptions of valid archives (plain and ZIP64): truncations, bit flips, every
    /// size, count and offset field and random aligned words set to 0, 2^31, 2^32−1, 2^64−1:
    /// every parse is Ok or Err, none panics or allocates what the bytes do not hold.
    #[test]
    fn mutated_archives_are_errors_not_panics() {
        use crate::rng::mutate::mutants;
        let a =
            NpyArray::new(vec![2, 3], NpyData::F32(vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0])).unwrap();
        let l = NpyArray::new(vec![3], NpyData::U8(vec![1, 0, 1])).unwrap();
        let plain = write_npz(&[("points", &a), ("label", &l)]).unwrap();
        let wide = zip64(&plain);
        assert_eq!(read_npz(&wide).unwrap(), read_npz(&plain).unwrap());
        let (mut tried, mut errors) = (0, 0);
        for (k, valid) in [plain, wide].iter().enumerate() {
            let fields = size_fields(valid);
            for m in mutants(valid, &fields, 23 + k as u64, 10_000) {
                tried += 1;
                errors += read_npz(&m).is_err() as usize;
            }
        }
        eprintln!("npz: {tried} malformed inputs, {errors} errors, 0 panics");
    }

    #[test]
    fn entries_pointing_at_one_member_many_times_are_refused() {
        let a = NpyArray::new(vec![64], NpyData::U8(vec![7; 64])).unwrap();
        let b = write_npz(&[("a", &a)]).unwrap();
        let eocd = b.len() - 22;
        let cd = rd32(&b, eocd + 16).unwrap() as usize;
        let entry = b[cd..eocd].to_vec();
        let mut out = b[..cd].to_vec();
        for _ in 0..100 {
            out.extend_from_slice(&entry);
        }
        out.extend_from_slice(&b[eocd..]);
        let eocd = out.len() - 22;
        out[eocd + 8..eocd + 12].copy_from_slice(&[100, 0, 100, 0]);
        let size = (entry.len() * 100) as u32;
        out[eocd + 12..eocd + 16].copy_from_slice(&size.to_le_bytes());
        let e = read_npz(&out).unwrap_err();
        assert!(e.contains("overlap"), "{e}");
    }
}
