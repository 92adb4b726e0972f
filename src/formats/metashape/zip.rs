//! Just enough of the zip format to take `doc.xml` out of a Metashape `.psz` (PKWARE
//! APPNOTE: end-of-central-directory record, central directory, local headers; stored or
//! deflated entries).

use super::super::error::FormatError;

fn u16_at(b: &[u8], i: usize) -> Option<usize> {
    Some(u16::from_le_bytes(b.get(i..i + 2)?.try_into().ok()?) as usize)
}
fn u32_at(b: &[u8], i: usize) -> Option<usize> {
    Some(u32::from_le_bytes(b.get(i..i + 4)?.try_into().ok()?) as usize)
}

/// Whether the bytes start like a zip archive.
pub fn is_zip(bytes: &[u8]) -> bool {
    bytes.starts_with(b"PK\x03\x04")
}

/// The uncompressed content of the entry `name`.
pub fn entry(file: &str, bytes: &[u8], name: &str) -> Result<Vec<u8>, FormatError> {
    let bad = |m: &str| FormatError::file(file, format!("not a readable zip archive: {m}"));
    let eocd = (0..bytes.len().saturating_sub(21))
        .rev()
        .find(|&i| bytes[i..].starts_with(b"PK\x05\x06"))
        .ok_or_else(|| bad("no end-of-central-directory record"))?;
    let count = u16_at(bytes, eocd + 10).ok_or_else(|| bad("truncated"))?;
    let mut at = u32_at(bytes, eocd + 16).ok_or_else(|| bad("truncated"))?;
    for _ in 0..count {
        if !bytes
            .get(at..)
            .is_some_and(|b| b.starts_with(b"PK\x01\x02"))
        {
            return Err(bad("broken central directory"));
        }
        let method = u16_at(bytes, at + 10).ok_or_else(|| bad("truncated"))?;
        let size = u32_at(bytes, at + 20).ok_or_else(|| bad("truncated"))?;
        let name_len = u16_at(bytes, at + 28).ok_or_else(|| bad("truncated"))?;
        let extra_len = u16_at(bytes, at + 30).ok_or_else(|| bad("truncated"))?;
        let comment_len = u16_at(bytes, at + 32).ok_or_else(|| bad("truncated"))?;
        let local = u32_at(bytes, at + 42).ok_or_else(|| bad("truncated"))?;
        let entry_name = bytes
            .get(at + 46..at + 46 + name_len)
            .ok_or_else(|| bad("truncated"))?;
        if entry_name == name.as_bytes() {
            let lname = u16_at(bytes, local + 26).ok_or_else(|| bad("truncated"))?;
            let lextra = u16_at(bytes, local + 28).ok_or_else(|| bad("truncated"))?;
            let start = local + 30 + lname + lextra;
            let data = bytes
                .get(start..start + size)
                .ok_or_else(|| bad("truncated entry"))?;
            return match method {
                0 => Ok(data.to_vec()),
                8 => miniz_oxide::inflate::decompress_to_vec(data)
                    .map_err(|e| bad(&format!("{name}: deflate error {e:?}"))),
                m => Err(bad(&format!(
                    "{name}: compression method {m} (expected stored or deflate)"
                ))),
            };
        }
        at += 46 + name_len + extra_len + comment_len;
    }
    Err(FormatError::file(
        file,
        format!("expected an entry {name:?} in the archive"),
    ))
}

#[cfg(test)]
pub(crate) mod tests {
    /// A one-entry zip with a stored entry (for tests of the `.psz` path).
    pub fn stored_zip(name: &str, content: &[u8]) -> Vec<u8> {
        let mut z = Vec::new();
        let crc = 0u32; // not checked by the reader
        z.extend_from_slice(b"PK\x03\x04");
        z.extend_from_slice(&[20, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
        z.extend_from_slice(&crc.to_le_bytes());
        z.extend_from_slice(&(content.len() as u32).to_le_bytes());
        z.extend_from_slice(&(content.len() as u32).to_le_bytes());
        z.extend_from_slice(&(name.len() as u16).to_le_bytes());
        z.extend_from_slice(&0u16.to_le_bytes());
        z.extend_from_slice(name.as_bytes());
        z.extend_from_slice(content);
        let cd = z.len();
        z.extend_from_slice(b"PK\x01\x02");
        z.extend_from_slice(&[20, 0, 20, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
        z.extend_from_slice(&crc.to_le_bytes());
        z.extend_from_slice(&(content.len() as u32).to_le_bytes());
        z.extend_from_slice(&(content.len() as u32).to_le_bytes());
        z.extend_from_slice(&(name.len() as u16).to_le_bytes());
        z.extend_from_slice(&[0; 12]);
        z.extend_from_slice(&0u32.to_le_bytes());
        z.extend_from_slice(name.as_bytes());
        let cd_len = z.len() - cd;
        z.extend_from_slice(b"PK\x05\x06");
        z.extend_from_slice(&[0, 0, 0, 0, 1, 0, 1, 0]);
        z.extend_from_slice(&(cd_len as u32).to_le_bytes());
        z.extend_from_slice(&(cd as u32).to_le_bytes());
        z.extend_from_slice(&[0, 0]);
        z
    }

    #[test]
    fn a_stored_entry_comes_back() {
        let z = stored_zip("doc.xml", b"<document/>");
        assert!(super::is_zip(&z));
        assert_eq!(
            super::entry("p.psz", &z, "doc.xml").unwrap(),
            b"<document/>"
        );
        let e = super::entry("p.psz", &z, "other.xml").unwrap_err();
        assert!(e.to_string().contains("other.xml"), "{e}");
    }
}
