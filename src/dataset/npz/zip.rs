//! The ZIP container of `.npz` files, as far as they need it: finding a member through the
//! central directory (ZIP64 included), reading it stored (method 0, `np.savez`) or deflated
//! (method 8, `np.savez_compressed`) with a cap on its size and a CRC-32 check, and writing
//! stored archives. Pure functions over bytes (the writer over any [`std::io::Write`]).

use std::borrow::Cow;

const LOCAL_SIG: u32 = 0x0403_4b50;
const CENTRAL_SIG: u32 = 0x0201_4b50;
const EOCD_SIG: u32 = 0x0605_4b50;
const ZIP64_LOCATOR_SIG: u32 = 0x0706_4b50;
const ZIP64_EOCD_SIG: u32 = 0x0606_4b50;
const EOCD_LEN: usize = 22;
const CENTRAL_LEN: usize = 46;
const LOCAL_LEN: usize = 30;
/// 1980-01-01 00:00, the earliest DOS date: what the writer stamps on members.
const DOS_DATE: u16 = (1 << 5) | 1;

/// A little-endian field `N` bytes long at `at`, or an error naming `what`.
fn le<const N: usize>(b: &[u8], at: usize, what: &str) -> Result<[u8; N], String> {
    at.checked_add(N)
        .and_then(|end| b.get(at..end))
        .and_then(|s| <[u8; N]>::try_from(s).ok())
        .ok_or_else(|| format!("truncated {what}"))
}

fn u16_at(b: &[u8], at: usize, what: &str) -> Result<u16, String> {
    le(b, at, what).map(u16::from_le_bytes)
}

fn u32_at(b: &[u8], at: usize, what: &str) -> Result<u32, String> {
    le(b, at, what).map(u32::from_le_bytes)
}

fn u64_at(b: &[u8], at: usize, what: &str) -> Result<u64, String> {
    le(b, at, what).map(u64::from_le_bytes)
}

fn to_usize(v: u64, what: &str) -> Result<usize, String> {
    usize::try_from(v).map_err(|_| format!("{what} {v} is out of range"))
}

/// A member of an archive, from its central directory entry.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entry {
    /// Compression method: 0 stored, 8 deflate.
    pub method: u16,
    /// CRC-32 of the uncompressed bytes.
    pub crc32: u32,
    /// Bytes as stored in the archive.
    pub compressed_size: u64,
    /// Bytes once decompressed.
    pub size: u64,
    /// Offset of the member's local header.
    pub local_offset: u64,
}

/// An archive: its bytes and where its central directory is.
#[derive(Debug, Clone, Copy)]
pub struct Archive<'a> {
    bytes: &'a [u8],
    central_offset: usize,
    central_len: usize,
    entries: u64,
}

impl<'a> Archive<'a> {
    /// Finds the end of central directory record (and the ZIP64 one when the classic fields
    /// overflowed) of `bytes`.
    pub fn new(bytes: &'a [u8]) -> Result<Archive<'a>, String> {
        let earliest = bytes.len().saturating_sub(EOCD_LEN + usize::from(u16::MAX));
        let eocd = (earliest..=bytes.len().saturating_sub(EOCD_LEN))
            .rev()
            .find(|&p| {
                u32_at(bytes, p, "").is_ok_and(|s| s == EOCD_SIG)
                    && u16_at(bytes, p + 20, "")
                        .is_ok_and(|c| p + EOCD_LEN + usize::from(c) <= bytes.len())
            })
            .ok_or("not a zip archive (no end of central directory record)")?;
        let what = "end of central directory record";
        let mut entries = u64::from(u16_at(bytes, eocd + 10, what)?);
        let mut central_len = u64::from(u32_at(bytes, eocd + 12, what)?);
        let mut central_offset = u64::from(u32_at(bytes, eocd + 16, what)?);
        if u16_at(bytes, eocd + 4, what)? != 0 || u16_at(bytes, eocd + 6, what)? != 0 {
            return Err("multi-disk archives are not supported".into());
        }
        if entries == 0xFFFF || central_len == 0xFFFF_FFFF || central_offset == 0xFFFF_FFFF {
            let what = "ZIP64 end of central directory locator";
            let loc = eocd
                .checked_sub(20)
                .filter(|&l| u32_at(bytes, l, what).is_ok_and(|s| s == ZIP64_LOCATOR_SIG))
                .ok_or(format!("missing {what}"))?;
            let at = to_usize(u64_at(bytes, loc + 8, what)?, "ZIP64 record offset")?;
            let what = "ZIP64 end of central directory record";
            if u32_at(bytes, at, what)? != ZIP64_EOCD_SIG {
                return Err(format!("bad {what} signature"));
            }
            entries = u64_at(bytes, at + 32, what)?;
            central_len = u64_at(bytes, at + 40, what)?;
            central_offset = u64_at(bytes, at + 48, what)?;
        }
        let central_offset = to_usize(central_offset, "central directory offset")?;
        let central_len = to_usize(central_len, "central directory size")?;
        if central_offset
            .checked_add(central_len)
            .is_none_or(|end| end > bytes.len())
        {
            return Err("the central directory lies outside the file".into());
        }
        Ok(Archive {
            bytes,
            central_offset,
            central_len,
            entries,
        })
    }

    /// The entry of the member called `name`, if there is one.
    pub fn find(&self, name: &str) -> Result<Option<Entry>, String> {
        let end = self.central_offset + self.central_len;
        let cd = self.bytes.get(self.central_offset..end).unwrap_or_default();
        let mut at = 0usize;
        for _ in 0..self.entries {
            let what = "central directory entry";
            if u32_at(cd, at, what)? != CENTRAL_SIG {
                return Err(format!("bad {what} signature at offset {at}"));
            }
            let name_len = usize::from(u16_at(cd, at + 28, what)?);
            let extra_len = usize::from(u16_at(cd, at + 30, what)?);
            let comment_len = usize::from(u16_at(cd, at + 32, what)?);
            let name_at = at + CENTRAL_LEN;
            let this = cd
                .get(name_at..name_at + name_len)
                .ok_or(format!("truncated {what}"))?;
            let extra_at = name_at + name_len;
            if this == name.as_bytes() {
                let extra = cd
                    .get(extra_at..extra_at + extra_len)
                    .ok_or(format!("truncated {what}"))?;
                return central_entry(cd, at, extra).map(Some);
            }
            at = extra_at + extra_len + comment_len;
        }
        Ok(None)
    }

    /// The member's bytes as stored, after its local header (whose name must be `name`).
    fn raw(&self, e: &Entry, name: &str) -> Result<&'a [u8], String> {
        let what = "local header";
        let at = to_usize(e.local_offset, "local header offset")?;
        if u32_at(self.bytes, at, what)? != LOCAL_SIG {
            return Err(format!("bad {what} signature"));
        }
        if u16_at(self.bytes, at + 6, what)? & 1 != 0 {
            return Err("encrypted members are not supported".into());
        }
        let name_len = usize::from(u16_at(self.bytes, at + 26, what)?);
        let extra_len = usize::from(u16_at(self.bytes, at + 28, what)?);
        let name_at = at + LOCAL_LEN;
        if self.bytes.get(name_at..name_at + name_len) != Some(name.as_bytes()) {
            return Err(format!("the {what} does not name {name}"));
        }
        let data_at = name_at + name_len + extra_len;
        let len = to_usize(e.compressed_size, "compressed size")?;
        data_at
            .checked_add(len)
            .and_then(|end| self.bytes.get(data_at..end))
            .ok_or_else(|| format!("the data of {name} ({len} bytes) runs past the end"))
    }

    /// At most the first `n` bytes of member `name` (entry `e`) decompressed, unchecked (the
    /// CRC covers the whole member): enough to read a header before deciding how much to
    /// accept.
    pub fn prefix(&self, e: &Entry, name: &str, n: usize) -> Result<Cow<'a, [u8]>, String> {
        let raw = self.raw(e, name)?;
        match e.method {
            0 => Ok(Cow::Borrowed(raw.get(..n).unwrap_or(raw))),
            8 => match miniz_oxide::inflate::decompress_to_vec_with_limit(raw, n) {
                Ok(v) => Ok(Cow::Owned(v)),
                Err(err) if err.status == miniz_oxide::inflate::TINFLStatus::HasMoreOutput => {
                    Ok(Cow::Owned(err.output))
                }
                Err(err) => Err(format!("deflate data of {name}: {err}")),
            },
            m => Err(method_err(m)),
        }
    }

    /// The whole of member `name` (entry `e`) decompressed, refused when its size is above
    /// `limit` (checked before decompressing, and while decompressing, so that a member that
    /// lies about its size cannot grow past it); its CRC-32 must match.
    pub fn read(&self, e: &Entry, name: &str, limit: u64) -> Result<Cow<'a, [u8]>, String> {
        if e.size > limit {
            return Err(format!(
                "{name} is {} bytes decompressed; at most {limit} accepted",
                e.size
            ));
        }
        let raw = self.raw(e, name)?;
        let data = match e.method {
            0 => Cow::Borrowed(raw),
            8 => {
                let cap = to_usize(e.size, "size")?;
                Cow::Owned(
                    miniz_oxide::inflate::decompress_to_vec_with_limit(raw, cap)
                        .map_err(|err| format!("deflate data of {name}: {err}"))?,
                )
            }
            m => return Err(method_err(m)),
        };
        if data.len() as u64 != e.size {
            return Err(format!(
                "{name} is {} bytes, its directory entry says {}",
                data.len(),
                e.size
            ));
        }
        let crc = crc32fast::hash(&data);
        if crc != e.crc32 {
            return Err(format!(
                "CRC-32 mismatch in {name}: {crc:08x}, the directory says {:08x}",
                e.crc32
            ));
        }
        Ok(data)
    }
}

fn method_err(m: u16) -> String {
    format!("compression method {m} is not supported (0 stored or 8 deflate)")
}

/// The entry at `at` of the central directory `cd`, whose extra field is `extra`.
fn central_entry(cd: &[u8], at: usize, extra: &[u8]) -> Result<Entry, String> {
    let what = "central directory entry";
    let mut e = Entry {
        method: u16_at(cd, at + 10, what)?,
        crc32: u32_at(cd, at + 16, what)?,
        compressed_size: u64::from(u32_at(cd, at + 20, what)?),
        size: u64::from(u32_at(cd, at + 24, what)?),
        local_offset: u64::from(u32_at(cd, at + 42, what)?),
    };
    if u16_at(cd, at + 8, what)? & 1 != 0 {
        return Err("encrypted members are not supported".into());
    }
    // The ZIP64 extra field (id 1) holds, in this order, those of the sizes and the offset
    // whose classic field is 0xFFFFFFFF.
    if ![e.size, e.compressed_size, e.local_offset].contains(&0xFFFF_FFFF) {
        return Ok(e);
    }
    let mut field = 0usize;
    let zip64 = loop {
        let id = u16_at(extra, field, "extra field")?;
        let len = usize::from(u16_at(extra, field + 2, "extra field")?);
        if id == 1 {
            break extra
                .get(field + 4..field + 4 + len)
                .ok_or("truncated ZIP64 extra field")?;
        }
        field += 4 + len;
    };
    let wide = [&mut e.size, &mut e.compressed_size, &mut e.local_offset]
        .into_iter()
        .filter(|v| **v == 0xFFFF_FFFF);
    for (i, v) in wide.enumerate() {
        *v = u64_at(zip64, 8 * i, "ZIP64 extra field")?;
    }
    Ok(e)
}

/// Writes a stored (method 0) archive member by member: local headers and data as they come,
/// then the central directory and its end record on [`StoredWriter::finish`].
pub struct StoredWriter<W: std::io::Write> {
    out: W,
    offset: u64,
    central: Vec<u8>,
    entries: u16,
}

/// An error of [`StoredWriter`]: the sink failed, or the archive needs ZIP64 (not written).
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// Writing failed.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// A size, offset or count does not fit the classic fields.
    #[error("{0}")]
    TooLarge(String),
}

impl<W: std::io::Write> StoredWriter<W> {
    /// A writer over `out`.
    pub fn new(out: W) -> Self {
        StoredWriter {
            out,
            offset: 0,
            central: Vec::new(),
            entries: 0,
        }
    }

    /// Appends member `name` holding `data`.
    pub fn add(&mut self, name: &str, data: &[u8]) -> Result<(), WriteError> {
        let too_large = || WriteError::TooLarge(format!("{name}: the archive would need ZIP64"));
        let size = u32::try_from(data.len())
            .ok()
            .filter(|&s| s != u32::MAX)
            .ok_or_else(too_large)?;
        let offset = u32::try_from(self.offset)
            .ok()
            .filter(|&o| o != u32::MAX)
            .ok_or_else(too_large)?;
        let name_len = u16::try_from(name.len()).map_err(|_| too_large())?;
        self.entries = self
            .entries
            .checked_add(1)
            .filter(|&n| n != u16::MAX)
            .ok_or_else(too_large)?;
        let crc = crc32fast::hash(data);
        // Version needed 2.0, no flags, stored, the DOS time and date, CRC and sizes.
        let common = |h: &mut Vec<u8>| {
            for v in [20u16, 0, 0, 0, DOS_DATE] {
                h.extend_from_slice(&v.to_le_bytes());
            }
            for v in [crc, size, size] {
                h.extend_from_slice(&v.to_le_bytes());
            }
            h.extend_from_slice(&name_len.to_le_bytes());
        };
        let mut local = LOCAL_SIG.to_le_bytes().to_vec();
        common(&mut local);
        local.extend_from_slice(&0u16.to_le_bytes());
        local.extend_from_slice(name.as_bytes());
        let c = &mut self.central;
        c.extend_from_slice(&CENTRAL_SIG.to_le_bytes());
        // Made by Unix, spec 2.0, so the external attributes are permissions.
        c.extend_from_slice(&(3u16 << 8 | 20).to_le_bytes());
        common(c);
        // No extra field or comment, disk 0, no internal attributes; rw-r--r--; the offset.
        for v in [0u16, 0, 0, 0] {
            c.extend_from_slice(&v.to_le_bytes());
        }
        c.extend_from_slice(&(0o100_644u32 << 16).to_le_bytes());
        c.extend_from_slice(&offset.to_le_bytes());
        c.extend_from_slice(name.as_bytes());
        self.out.write_all(&local)?;
        self.out.write_all(data)?;
        self.offset += (local.len() + data.len()) as u64;
        Ok(())
    }

    /// Writes the central directory and its end record; returns the sink.
    pub fn finish(mut self) -> Result<W, WriteError> {
        let too_large = || WriteError::TooLarge("the archive would need ZIP64".into());
        let at = u32::try_from(self.offset).map_err(|_| too_large())?;
        let len = u32::try_from(self.central.len()).map_err(|_| too_large())?;
        let mut end = EOCD_SIG.to_le_bytes().to_vec();
        for v in [0u16, 0, self.entries, self.entries] {
            end.extend_from_slice(&v.to_le_bytes());
        }
        end.extend_from_slice(&len.to_le_bytes());
        end.extend_from_slice(&at.to_le_bytes());
        end.extend_from_slice(&0u16.to_le_bytes());
        self.out.write_all(&self.central)?;
        self.out.write_all(&end)?;
        self.out.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One member for [`hand_built`]: its name, method, bytes as stored, CRC-32 and size.
    struct Member<'a> {
        name: &'a str,
        method: u16,
        stored: Vec<u8>,
        crc: u32,
        size: u64,
    }

    fn member<'a>(name: &'a str, data: &[u8], deflate: bool) -> Member<'a> {
        Member {
            name,
            method: if deflate { 8 } else { 0 },
            stored: if deflate {
                miniz_oxide::deflate::compress_to_vec(data, 6)
            } else {
                data.to_vec()
            },
            crc: crc32fast::hash(data),
            size: data.len() as u64,
        }
    }

    /// An archive built field by field, independent of [`StoredWriter`]; with `zip64`, the
    /// sizes and offsets go in ZIP64 extra fields and records, as Python's zipfile writes
    /// them for large members.
    fn hand_built(members: &[Member], zip64: bool, comment: &[u8]) -> Vec<u8> {
        let (mut out, mut cd) = (Vec::new(), Vec::new());
        let p16 = |v: &mut Vec<u8>, x: u16| v.extend_from_slice(&x.to_le_bytes());
        let p32 = |v: &mut Vec<u8>, x: u32| v.extend_from_slice(&x.to_le_bytes());
        for m in members {
            let offset = out.len() as u64;
            let classic = |v: u64| if zip64 { u32::MAX } else { v as u32 };
            let mut extra = Vec::new();
            if zip64 {
                p16(&mut extra, 1);
                p16(&mut extra, 24);
                for v in [m.size, m.stored.len() as u64, offset] {
                    extra.extend_from_slice(&v.to_le_bytes());
                }
            }
            p32(&mut out, LOCAL_SIG);
            for v in [45, 0, m.method, 0, DOS_DATE] {
                p16(&mut out, v);
            }
            for v in [m.crc, classic(m.stored.len() as u64), classic(m.size)] {
                p32(&mut out, v);
            }
            p16(&mut out, m.name.len() as u16);
            p16(&mut out, 0);
            out.extend_from_slice(m.name.as_bytes());
            out.extend_from_slice(&m.stored);
            p32(&mut cd, CENTRAL_SIG);
            for v in [45, 45, 0, m.method, 0, DOS_DATE] {
                p16(&mut cd, v);
            }
            for v in [m.crc, classic(m.stored.len() as u64), classic(m.size)] {
                p32(&mut cd, v);
            }
            for v in [m.name.len() as u16, extra.len() as u16, 0, 0, 0] {
                p16(&mut cd, v);
            }
            p32(&mut cd, 0);
            p32(&mut cd, classic(offset));
            cd.extend_from_slice(m.name.as_bytes());
            cd.extend_from_slice(&extra);
        }
        let (cd_at, n) = (out.len() as u64, members.len() as u64);
        out.extend_from_slice(&cd);
        if zip64 {
            let record = out.len() as u64;
            p32(&mut out, ZIP64_EOCD_SIG);
            out.extend_from_slice(&44u64.to_le_bytes());
            for v in [45, 45] {
                p16(&mut out, v);
            }
            for v in [0, 0] {
                p32(&mut out, v);
            }
            for v in [n, n, cd.len() as u64, cd_at] {
                out.extend_from_slice(&v.to_le_bytes());
            }
            p32(&mut out, ZIP64_LOCATOR_SIG);
            p32(&mut out, 0);
            out.extend_from_slice(&record.to_le_bytes());
            p32(&mut out, 1);
        }
        p32(&mut out, EOCD_SIG);
        let count = if zip64 { u16::MAX } else { n as u16 };
        for v in [0, 0, count, count] {
            p16(&mut out, v);
        }
        let wide = |v: u64| if zip64 { u32::MAX } else { v as u32 };
        p32(&mut out, wide(cd.len() as u64));
        p32(&mut out, wide(cd_at));
        p16(&mut out, comment.len() as u16);
        out.extend_from_slice(comment);
        out
    }

    fn whole(bytes: &[u8], name: &str) -> Result<Vec<u8>, String> {
        let a = Archive::new(bytes)?;
        let e = a.find(name)?.ok_or("absent")?;
        a.read(&e, name, u64::MAX).map(|d| d.into_owned())
    }

    #[test]
    fn stored_deflated_and_zip64_members_read_back() {
        let data: Vec<u8> = (0..5000u32).flat_map(|i| (i % 251).to_le_bytes()).collect();
        for (deflate, zip64, comment) in [
            (false, false, &b""[..]),
            (true, false, b"a comment"),
            (false, true, b""),
            (true, true, &[0u8; 65535][..]),
        ] {
            let bytes = hand_built(
                &[
                    member("a.npy", b"first", deflate),
                    member("hidden.npy", &data, deflate),
                ],
                zip64,
                comment,
            );
            let tag = format!("deflate {deflate}, zip64 {zip64}");
            assert_eq!(whole(&bytes, "hidden.npy").unwrap(), data, "{tag}");
            assert_eq!(whole(&bytes, "a.npy").unwrap(), b"first", "{tag}");
            let a = Archive::new(&bytes).unwrap();
            assert_eq!(a.find("ee_pos.npy").unwrap(), None, "{tag}");
            let e = a.find("hidden.npy").unwrap().unwrap();
            assert_eq!(
                &a.prefix(&e, "hidden.npy", 7).unwrap()[..],
                &data[..7],
                "{tag}"
            );
        }
    }

    #[test]
    fn the_writer_round_trips_through_the_reader() {
        let mut w = StoredWriter::new(Vec::new());
        w.add("x.npy", b"hello").unwrap();
        w.add("y.npy", b"").unwrap();
        let bytes = w.finish().unwrap();
        assert_eq!(whole(&bytes, "x.npy").unwrap(), b"hello");
        assert_eq!(whole(&bytes, "y.npy").unwrap(), b"");
        assert_eq!(Archive::new(&bytes).unwrap().find("z.npy").unwrap(), None);
    }

    #[test]
    fn malformed_archives_are_errors() {
        let data = vec![7u8; 3000];
        let good = hand_built(&[member("hidden.npy", &data, false)], false, b"");
        // Every truncation is an error, never a panic.
        for cut in 0..good.len() {
            let r = whole(&good[..cut], "hidden.npy");
            assert!(r.is_err(), "cut at {cut}");
        }
        assert!(whole(b"", "hidden.npy").unwrap_err().contains("not a zip"));
        // A flipped data byte fails the CRC, stored or deflated.
        let mut bad = good.clone();
        bad[100] ^= 1;
        assert!(
            whole(&bad, "hidden.npy")
                .unwrap_err()
                .contains("CRC-32 mismatch in hidden.npy")
        );
        let mut m = member("hidden.npy", &data, true);
        m.crc ^= 1;
        let e = whole(&hand_built(&[m], false, b""), "hidden.npy").unwrap_err();
        assert!(e.contains("CRC-32"), "{e}");
        // Garbage instead of deflate data; an unknown method.
        let mut m = member("hidden.npy", &data, true);
        m.stored = vec![0xff; 40];
        let e = whole(&hand_built(&[m], false, b""), "hidden.npy").unwrap_err();
        assert!(e.contains("deflate data of hidden.npy"), "{e}");
        let mut m = member("hidden.npy", &data, false);
        m.method = 12;
        let e = whole(&hand_built(&[m], false, b""), "hidden.npy").unwrap_err();
        assert!(e.contains("method 12"), "{e}");
        // A local header that names another member.
        let mut bad = good.clone();
        bad[30] = b'H';
        assert!(
            whole(&bad, "hidden.npy")
                .unwrap_err()
                .contains("does not name")
        );
    }

    #[test]
    fn members_that_lie_about_their_size_are_capped() {
        // 16 MiB of zeros deflate to a few KiB: a bomb-like member.
        let zeros = vec![0u8; 16 << 20];
        let m = member("hidden.npy", &zeros, true);
        assert!(m.stored.len() < 64 << 10);
        let bytes = hand_built(&[m], false, b"");
        let a = Archive::new(&bytes).unwrap();
        let e = a.find("hidden.npy").unwrap().unwrap();
        let err = a.read(&e, "hidden.npy", 1 << 20).unwrap_err();
        assert!(
            err.contains("16777216 bytes decompressed; at most 1048576"),
            "{err}"
        );
        // The entry claims 1 KiB: decompressing stops there.
        let mut m = member("hidden.npy", &zeros, true);
        m.size = 1024;
        let bytes = hand_built(&[m], false, b"");
        let a = Archive::new(&bytes).unwrap();
        let e = a.find("hidden.npy").unwrap().unwrap();
        let err = a.read(&e, "hidden.npy", 1 << 20).unwrap_err();
        assert!(err.contains("deflate data of hidden.npy"), "{err}");
        assert_eq!(a.prefix(&e, "hidden.npy", 100).unwrap().len(), 100);
        // A stored entry claiming more than the file holds.
        let mut m = member("hidden.npy", b"abc", false);
        m.stored = b"abc".to_vec();
        m.size = 3;
        let mut bytes = hand_built(&[m], false, b"");
        let cd = bytes.len() - EOCD_LEN - CENTRAL_LEN - "hidden.npy".len();
        bytes[cd + 20..cd + 24].copy_from_slice(&u32::MAX.to_le_bytes());
        let err = whole(&bytes, "hidden.npy").unwrap_err();
        assert!(
            err.contains("ZIP64 extra field") || err.contains("extra field"),
            "{err}"
        );
        bytes[cd + 20..cd + 24].copy_from_slice(&1_000_000u32.to_le_bytes());
        let err = whole(&bytes, "hidden.npy").unwrap_err();
        assert!(err.contains("runs past the end"), "{err}");
    }
}
