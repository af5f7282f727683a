//! The importer's readers against real files and GDAL's own tools.

mod crs;
mod export;
mod gdal;
mod geotiff;
mod metashape;
mod roundtrip;
mod site;
mod taglab;

/// `import` is a layer above `site`, `embed` and `util`: it may use those, `error` and
/// itself, and nothing of the stages downstream (ARCHITECTURE.md's code map).
#[test]
fn import_uses_only_site_embed_util_and_error() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src/import");
    let allowed = [
        "crate::import",
        "crate::site",
        "crate::embed",
        "crate::util",
        "crate::error",
        "crate::Error",
        "crate::Result",
        "crate::{Error, Result}",
    ];
    let mut offenders = Vec::new();
    let mut files = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "rs") {
            continue;
        }
        files += 1;
        let text = std::fs::read_to_string(&path).unwrap();
        for (n, line) in text.lines().enumerate() {
            if line.trim_start().starts_with("//") {
                continue;
            }
            let mut rest = line;
            while let Some(at) = rest.find("crate::") {
                let tail = &rest[at..];
                if !allowed.iter().any(|a| tail.starts_with(a)) {
                    offenders.push(format!("{}:{}: {}", path.display(), n + 1, line.trim()));
                }
                rest = &rest[at + 7..];
            }
            for outside in ["reefscout::", "super::super::"] {
                if line.contains(outside) {
                    offenders.push(format!("{}:{}: {}", path.display(), n + 1, line.trim()));
                }
            }
        }
    }
    assert!(files >= 8, "{files} files in {}", dir.display());
    assert!(
        offenders.is_empty(),
        "import reaches outside its layer:\n{}",
        offenders.join("\n")
    );
}
