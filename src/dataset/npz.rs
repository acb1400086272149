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

/// CRC-32 (IEEE 802.3, as ZIP uses).
pub fn crc32(data: &[u8]) -> u32 {
    static TABLE: std::sync::OnceLock<[u32; 256]> = std::sync::OnceLock::new();
    let t = TABLE.get_or_init(|| {
        let mut t = [0u32; 256];
        for (i, e) in t.iter_mut().enumerate() {
            let mut c = i as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xEDB8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
            *e = c;
        }
        t
    });
    let mut c = !0u32;
    for &b in data {
        c = t[((c ^ b as u32) & 0xff) as usize] ^ (c >> 8);
    }
    !c
}

fn u16le(out: &mut Vec<u8>, v: u16) {
    out.extend_from_slice(&v.to_le_bytes());
}
fn u32le(out: &mut Vec<u8>, v: u32) {
    out.extend_from_slice(&v.to_le_bytes());
}

/// The bytes of an `.npz` holding `arrays` as `NAME.npy` members, in the given order.
pub fn write_npz(arrays: &[(&str, &NpyArray)]) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    let mut central = Vec::new();
    let big = |v: usize, what: &str| -> Result<u32, String> {
        u32::try_from(v).map_err(|_| format!("{what} of {v} bytes needs ZIP64 (over 4 GiB)"))
    };
    for (name, a) in arrays {
        let file = format!("{name}.npy");
        let data = a.to_bytes();
        let crc = crc32(&data);
        let size = big(data.len(), &file)?;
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
        out.extend_from_slice(&data);
    }
    let cd_offset = big(out.len(), "archive")?;
    let cd_size = big(central.len(), "central directory")?;
    out.extend_from_slice(&central);
    let n = u16::try_from(arrays.len()).map_err(|_| "more than 65535 members".to_string())?;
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

fn rd16(b: &[u8], at: usize) -> Result<u16, String> {
    b.get(at..at + 2)
        .map(|s| u16::from_le_bytes([s[0], s[1]]))
        .ok_or_else(|| "the archive is truncated".to_string())
}
fn rd32(b: &[u8], at: usize) -> Result<u32, String> {
    b.get(at..at + 4)
        .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
        .ok_or_else(|| "the archive is truncated".to_string())
}
fn rd64(b: &[u8], at: usize) -> Result<u64, String> {
    b.get(at..at + 8)
        .map(|s| u64::from_le_bytes(s.try_into().expect("8 bytes")))
        .ok_or_else(|| "the archive is truncated".to_string())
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
        let at = rd64(b, eocd - 20 + 8)? as usize;
        if rd32(b, at)? != END64 {
            return Err("bad ZIP64 end-of-central-directory record".into());
        }
        entries = rd64(b, at + 32)?;
        cd_offset = rd64(b, at + 48)?;
    }
    let mut at = cd_offset as usize;
    let mut out = Vec::new();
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
        let name = b
            .get(at + 46..at + 46 + nlen)
            .ok_or("the archive is truncated")?;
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
        let l = local as usize;
        if rd32(b, l)? != LOCAL {
            return Err(format!("{name}: bad local header"));
        }
        let start = l + 30 + rd16(b, l + 26)? as usize + rd16(b, l + 28)? as usize;
        let data = b
            .get(start..start + csize as usize)
            .ok_or_else(|| format!("{name}: the archive is truncated"))?;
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
}
