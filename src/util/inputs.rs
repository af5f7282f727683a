//! Bounded reads: every input file is checked to be a regular file within a size limit
//! before it is opened, because opening a FIFO blocks forever and a device never ends; and
//! every image is decoded within one set of limits, whichever stage reads it.

use crate::util::memory::{human_bytes, total_bytes};
use crate::util::paths::file_kind;
use crate::{Error, Result};
use std::path::Path;

/// The largest text input read whole (64 MiB): `site.toml`, `cameras.csv`, a clicks file,
/// an experiment file. A bigger one is refused unread.
pub const MAX_TEXT_BYTES: u64 = 64 << 20;

/// The longest image side a decoder is allowed to allocate for, in pixels.
pub const MAX_IMAGE_SIDE: u32 = 32_768;
/// The most bytes one decoded image may take (its header's width × height × channels ×
/// bytes per sample): 512 MiB, e.g. a 16-bit RGBA image of 8 000 × 8 000 px. A batch decodes
/// a few images at once, so this bounds the decoders' memory before they allocate.
pub const MAX_DECODED_BYTES: u64 = 512 << 20;

/// The decoder limits every image is read with ([`MAX_IMAGE_SIDE`], [`MAX_DECODED_BYTES`]).
pub fn decoder_limits() -> image::Limits {
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    limits.max_alloc = Some(MAX_DECODED_BYTES);
    limits
}

/// Refuses a path that is not a regular file (a directory, FIFO, device or socket; a
/// symlink is followed) or a file over `max_bytes`, before it is opened. `what` names the
/// kind of file in the message. Returns its size.
pub fn check_regular_file(path: &Path, what: &str, max_bytes: u64) -> Result<u64> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io("read", path, e))?;
    if !meta.is_file() {
        return Err(Error::format(
            path,
            format!("{what} is not a regular file (it is {})", file_kind(&meta)),
        ));
    }
    if meta.len() > max_bytes {
        return Err(Error::format(
            path,
            format!(
                "{what} is {}, over the {} limit",
                human_bytes(meta.len() as u128),
                human_bytes(max_bytes as u128)
            ),
        ));
    }
    Ok(meta.len())
}

/// Reads a text input whole, refusing a non-regular file or one over [`MAX_TEXT_BYTES`]
/// before reading it; `what` names the kind of file in the message.
pub fn read_text(path: &Path, what: &str) -> Result<String> {
    check_regular_file(path, what, MAX_TEXT_BYTES)?;
    std::fs::read_to_string(path).map_err(|e| Error::io("read", path, e))
}

/// Refuses reading the regular file `path` whole when it is larger than the machine's
/// memory; `what` names the kind of file. Returns its size.
pub fn check_file_fits(path: &Path, what: &str) -> Result<u64> {
    let size = check_regular_file(path, what, u64::MAX)?;
    if let Some(total) = total_bytes() {
        if size > total {
            return Err(Error::format(
                path,
                format!(
                    "{what} is {}, more than this machine's {} of memory",
                    human_bytes(size as u128),
                    human_bytes(total as u128)
                ),
            ));
        }
    }
    Ok(size)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_directory_or_an_oversized_file_is_refused_unread_and_sizes_print_compactly() {
        let dir = tempfile::tempdir().unwrap();
        let e = check_regular_file(dir.path(), "clicks file", 10).unwrap_err();
        assert!(e
            .to_string()
            .contains("clicks file is not a regular file (it is a directory)"));
        let f = dir.path().join("big.txt");
        std::fs::write(&f, vec![b'a'; 3000]).unwrap();
        let e = check_regular_file(&f, "site file", 2048)
            .unwrap_err()
            .to_string();
        assert!(
            e.ends_with("site file is 2.9 KiB, over the 2.0 KiB limit"),
            "{e}"
        );
        assert_eq!(check_regular_file(&f, "site file", 3000).unwrap(), 3000);
        assert_eq!(read_text(&f, "site file").unwrap().len(), 3000);
    }
}
