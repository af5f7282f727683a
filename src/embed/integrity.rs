//! Checks that keep `embed` from continuing on inputs it cannot trust: a fingerprint of
//! each image file, so a resume notices a file that changed since its partial store began,
//! and the check of the model's output (NaN and Inf refused, naming the image and the
//! patch row; zero vectors counted for a warning).

use crate::{Error, Result};
use sha2::{Digest, Sha256};
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// Bytes hashed at each end of a file by [`fingerprint`].
pub const SAMPLE_BYTES: u64 = 64 << 10;

/// A cheap fingerprint of a file: its size, its modification time (nanoseconds) and the
/// sha256 of its first and last [`SAMPLE_BYTES`] (the whole file when it is shorter than
/// both), as `size:mtime:hash`. Any rewrite changes the modification time; a copy with an
/// old time but other bytes changes the size or the sampled hash in practice.
pub fn fingerprint(path: &Path) -> Result<String> {
    let io = |e| Error::io("read", path, e);
    let mut file = std::fs::File::open(path).map_err(io)?;
    let meta = file.metadata().map_err(io)?;
    let size = meta.len();
    let mtime = meta
        .modified()
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map_or(0, |d| d.as_nanos());
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; SAMPLE_BYTES as usize];
    let head = read_up_to(&mut file, &mut buf).map_err(io)?;
    hasher.update(&buf[..head]);
    if size > 2 * SAMPLE_BYTES {
        file.seek(SeekFrom::End(-(SAMPLE_BYTES as i64)))
            .map_err(io)?;
    }
    if size > SAMPLE_BYTES {
        let tail = read_up_to(&mut file, &mut buf).map_err(io)?;
        hasher.update(&buf[..tail]);
    }
    let hash: String = hasher.finalize()[..16]
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    Ok(format!("{size}:{mtime}:{hash}"))
}

/// Fills `buf` as far as the file allows; returns the bytes read.
fn read_up_to(file: &mut std::fs::File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match file.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}

/// What [`check_tokens`] found besides refusals: the zero patch vectors.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TokenStats {
    /// Patch vectors that are all zero (their cosine with anything is 0).
    pub zero_vectors: usize,
    /// The first one, as (image name, patch row).
    pub first_zero: Option<(String, usize)>,
}

impl TokenStats {
    /// Adds another batch's counts.
    pub fn add(&mut self, other: TokenStats) {
        self.zero_vectors += other.zero_vectors;
        if self.first_zero.is_none() {
            self.first_zero = other.first_zero;
        }
    }

    /// The one-line warning for the zero vectors, if there were any.
    pub fn warning(&self, model: &Path) -> Option<String> {
        let (name, row) = self.first_zero.as_ref()?;
        Some(format!(
            "{}: {} patch vector{} of the output are all zero (first: image {name}, patch row {row}); they match nothing",
            model.display(),
            self.zero_vectors,
            if self.zero_vectors == 1 { "" } else { "s" }
        ))
    }
}

/// Checks the patch tokens of a batch, `values` `[names.len(), patches, dim]`: a NaN or Inf
/// is refused naming the model, the image and the patch row; zero vectors are counted.
pub fn check_tokens(
    model: &Path,
    names: &[&str],
    values: &[f32],
    patches: usize,
    dim: usize,
) -> Result<TokenStats> {
    let mut stats = TokenStats::default();
    let per_image = patches * dim;
    if dim == 0 || values.len() != names.len() * per_image {
        return Err(Error::format(
            model,
            format!(
                "output holds {} patch values for {} images of {patches} × {dim}",
                values.len(),
                names.len()
            ),
        ));
    }
    for (name, image) in names.iter().zip(values.chunks_exact(per_image.max(1))) {
        for (row, v) in image.chunks_exact(dim).enumerate() {
            if let Some(k) = v.iter().position(|x| !x.is_finite()) {
                return Err(Error::format(
                    model,
                    format!(
                        "output holds {} for image {name}, patch row {row}, dim {k}; NaN and Inf are refused",
                        v[k]
                    ),
                ));
            }
            if v.iter().all(|&x| x == 0.0) {
                stats.zero_vectors += 1;
                if stats.first_zero.is_none() {
                    stats.first_zero = Some((name.to_string(), row));
                }
            }
        }
    }
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingerprint_changes_with_content_and_size() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.jpg");
        let big: Vec<u8> = (0..300_000u32).map(|i| (i % 251) as u8).collect();
        std::fs::write(&p, &big).unwrap();
        let a = fingerprint(&p).unwrap();
        assert_eq!(a, fingerprint(&p).unwrap());
        let mtime = std::fs::metadata(&p).unwrap().modified().unwrap();
        let mut tail = big.clone();
        *tail.last_mut().unwrap() ^= 1;
        std::fs::write(&p, &tail).unwrap();
        // Same size, same mtime as before: only the sampled hash can tell.
        let t = std::fs::File::options().write(true).open(&p).unwrap();
        t.set_modified(mtime).unwrap();
        assert_eq!(
            a.split(':').nth(1),
            fingerprint(&p).unwrap().split(':').nth(1)
        );
        assert_ne!(
            a.split(':').nth(2),
            fingerprint(&p).unwrap().split(':').nth(2)
        );
        std::fs::write(&p, b"short").unwrap();
        assert!(fingerprint(&p).unwrap().starts_with("5:"));
    }

    #[test]
    fn tokens_nan_named_and_zeros_counted() {
        let m = Path::new("m.onnx");
        let mut v = vec![1.0f32; 2 * 3 * 2];
        v[2 * 3 + 2] = 0.0;
        v[2 * 3 + 3] = 0.0;
        let s = check_tokens(m, &["a.jpg", "b.jpg"], &v, 3, 2).unwrap();
        assert_eq!(s.zero_vectors, 1);
        assert_eq!(s.first_zero, Some(("b.jpg".into(), 1)));
        assert!(s.warning(m).unwrap().contains("b.jpg, patch row 1"));
        v[2 * 3 + 5] = f32::NAN;
        let e = check_tokens(m, &["a.jpg", "b.jpg"], &v, 3, 2)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("image b.jpg, patch row 2, dim 1") && e.contains("m.onnx"),
            "{e}"
        );
    }
}
