//! The store file without a model: written in pieces through `PartialStore`, read back
//! through `StoreFile` (memory-mapped, zero-copy for f32 in order, converted otherwise), and
//! through the `safetensors` crate as any Python reader would; resume decisions; refusals.

use crate::common::{rng, tempdir, uniform};
use reefscout::store::file::{
    partial_path, progress_path, PartialStore, Resume, StoreDtype, StoreFile, StoreJob, StoreMeta,
    FORMAT,
};
use std::path::Path;

fn job(n: usize, dtype: StoreDtype) -> StoreJob {
    StoreJob {
        model: "m.onnx".into(),
        model_sha256: "ab".repeat(32),
        size: 28,
        patch_size: 14,
        images: (0..n).map(|i| format!("dir/img {i}.png")).collect(),
        dtype,
        inference: Default::default(),
    }
}

fn meta(job: StoreJob, dim: usize) -> StoreMeta {
    StoreMeta {
        grid_side: job.grid_side(),
        job,
        dim,
        cls: true,
        registers: 4,
    }
}

/// Writes a complete store of `n` images (rows appended in chunks of 2) and returns the
/// values written.
fn write_store(out: &Path, n: usize, dim: usize, dtype: StoreDtype) -> Vec<f32> {
    let values = uniform(&mut rng(7), n * 4 * dim);
    let mut w = PartialStore::create(out, meta(job(n, dtype), dim)).unwrap();
    for chunk in values.chunks(2 * 4 * dim) {
        w.append(chunk).unwrap();
    }
    w.finish().unwrap();
    values
}

#[test]
fn an_f32_store_reads_back_mapped_in_order_and_copied_out_of_order() {
    let dir = tempdir();
    let out = dir.path().join("s.safetensors");
    let values = write_store(&out, 5, 3, StoreDtype::F32);
    assert!(!partial_path(&out).exists() && !progress_path(&out).exists());

    let f = StoreFile::open(&out).unwrap();
    assert_eq!(*f.meta(), meta(job(5, StoreDtype::F32), 3));
    assert_eq!(f.data_offset() % 8, 0);
    assert_eq!(f.file_bytes(), f.data_offset() + values.len() * 4);
    assert_eq!(f.image_index("dir/img 3.png"), Some(3));
    assert_eq!(f.image_index("img 3.png"), None);

    let all = f.patch_store(&[0, 1, 2, 3, 4]).unwrap();
    assert!(
        all.is_mapped(),
        "f32 in store order is borrowed from the map"
    );
    assert_eq!(all.data(), &values[..]);

    let some = f.patch_store(&[4, 1]).unwrap();
    assert!(!some.is_mapped());
    assert_eq!((some.images(), some.patches(), some.dim()), (2, 4, 3));
    assert_eq!(some.image(0), &values[4 * 12..5 * 12]);
    assert_eq!(some.image(1), &values[12..24]);

    let err = f.patch_store(&[0, 5]).unwrap_err().to_string();
    assert!(
        err.contains("s.safetensors") && err.contains("row 5"),
        "{err}"
    );
}

#[test]
fn an_f16_store_converts_on_read() {
    let dir = tempdir();
    let out = dir.path().join("h.safetensors");
    let values = write_store(&out, 3, 8, StoreDtype::F16);
    let f = StoreFile::open(&out).unwrap();
    assert_eq!(f.meta().job.dtype, StoreDtype::F16);
    assert_eq!(f.file_bytes(), f.data_offset() + values.len() * 2);
    let s = f.patch_store(&[0, 1, 2]).unwrap();
    assert!(!s.is_mapped());
    for (a, b) in s.data().iter().zip(&values) {
        assert_eq!(*a, half::f16::from_f32(*b).to_f32());
    }
}

#[test]
fn the_file_is_plain_safetensors_with_the_documented_metadata() {
    let dir = tempdir();
    let out = dir.path().join("s.safetensors");
    let values = write_store(&out, 4, 2, StoreDtype::F32);
    let bytes = std::fs::read(&out).unwrap();
    let (_, st) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let md = st.metadata().as_ref().unwrap();
    assert_eq!(md["format"], FORMAT);
    assert_eq!(md["model"], "m.onnx");
    assert_eq!(md["model_sha256"], "ab".repeat(32));
    assert_eq!(md["size"], "28");
    assert_eq!(md["patch_size"], "14");
    assert_eq!(md["grid_side"], "2");
    assert_eq!(md["dtype"], "F32");
    assert_eq!(md["cls"], "true");
    assert_eq!(md["registers"], "4");
    let names: Vec<String> = serde_json::from_str(&md["images"]).unwrap();
    assert_eq!(names, job(4, StoreDtype::F32).images);
    let t = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let p = t.tensor("patches").unwrap();
    assert_eq!(p.shape(), &[4, 4, 2]);
    assert_eq!(p.data(), bytemuck::cast_slice::<f32, u8>(&values));
}

#[test]
fn a_partial_store_resumes_only_for_the_same_job() {
    let dir = tempdir();
    let out = dir.path().join("s.safetensors");
    let the_job = job(6, StoreDtype::F32);
    assert!(matches!(
        PartialStore::find(&out, &the_job).unwrap(),
        Resume::Fresh { notice: None }
    ));
    let mut w = PartialStore::create(&out, meta(the_job.clone(), 3)).unwrap();
    w.append(&[0.5; 2 * 12]).unwrap();
    drop(w);
    assert!(!out.exists(), "nothing at STORE before the end");

    match PartialStore::find(&out, &the_job).unwrap() {
        Resume::Continue(p) => {
            assert_eq!(p.completed(), 2);
            assert_eq!(p.meta().dim, 3);
        }
        Resume::Fresh { notice } => panic!("did not resume: {notice:?}"),
    }
    let mut other = the_job.clone();
    other.model_sha256 = "cd".repeat(32);
    let mut fewer = the_job.clone();
    fewer.images.pop();
    let mut half = the_job.clone();
    half.dtype = StoreDtype::F16;
    for changed in [other, fewer, half] {
        match PartialStore::find(&out, &changed).unwrap() {
            Resume::Fresh { notice: Some(n) } => {
                assert!(
                    n.contains("s.safetensors.partial") && n.contains("starting over"),
                    "{n}"
                )
            }
            _ => panic!("resumed a partial of another job"),
        }
    }
    std::fs::write(progress_path(&out), "{not json").unwrap();
    assert!(matches!(
        PartialStore::find(&out, &the_job).unwrap(),
        Resume::Fresh { notice: Some(_) }
    ));
}

#[test]
fn an_unfinished_store_is_never_renamed() {
    let dir = tempdir();
    let out = dir.path().join("s.safetensors");
    let mut w = PartialStore::create(&out, meta(job(3, StoreDtype::F32), 2)).unwrap();
    w.append(&[1.0; 8]).unwrap();
    let err = w.finish().unwrap_err().to_string();
    assert!(err.contains("1 of 3"), "{err}");
    assert!(!out.exists());
}

#[test]
fn open_refuses_foreign_and_truncated_files_naming_them() {
    let dir = tempdir();
    // A safetensors file with a `patches` tensor but no reefscout metadata.
    let plain = dir.path().join("plain.safetensors");
    let data = vec![0u8; 4 * 4 * 2];
    let view = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![1, 4, 2], &data)
        .unwrap();
    std::fs::write(
        &plain,
        safetensors::serialize([("patches", view)], None).unwrap(),
    )
    .unwrap();
    let err = StoreFile::open(&plain).unwrap_err().to_string();
    assert!(
        err.contains("plain.safetensors") && err.contains("format"),
        "{err}"
    );

    let out = dir.path().join("s.safetensors");
    write_store(&out, 2, 2, StoreDtype::F32);
    let bytes = std::fs::read(&out).unwrap();
    let cut = dir.path().join("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() - 4]).unwrap();
    let err = StoreFile::open(&cut).unwrap_err().to_string();
    assert!(err.contains("cut.safetensors"), "{err}");

    let missing = dir.path().join("nope.safetensors");
    let err = StoreFile::open(&missing).unwrap_err().to_string();
    assert!(err.contains("nope.safetensors"), "{err}");
}
