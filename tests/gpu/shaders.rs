//! Every WGSL kernel the GPU engine compiles parses and validates with naga, and the
//! sources compiled into the binary are exactly the files under `shaders/`.

use naga::valid::{Capabilities, ValidationFlags, Validator};
use reefscout::score::shaders::{Kernel, SCORE_COMMON, SCORE_COMMON_FILE};

fn validate(name: &str, src: &str) {
    let module = naga::front::wgsl::parse_str(src)
        .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(src)));
    Validator::new(ValidationFlags::all(), Capabilities::all())
        .validate(&module)
        .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(src)));
}

#[test]
fn every_kernel_validates_with_naga() {
    for k in Kernel::ALL {
        validate(k.file(), k.source());
    }
}

/// Every `.wgsl` file on disk is a kernel (or the score kernels' prelude), and its kernel's
/// source is exactly the file (after the prelude), so a new file cannot be left out of the
/// enum (and so of the naga test).
#[test]
fn every_wgsl_file_is_a_kernel_and_validates() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).expect("read shaders/") {
        let path = entry.expect("dir entry").path();
        if path.extension().and_then(|e| e.to_str()) != Some("wgsl") {
            continue;
        }
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        let src = std::fs::read_to_string(&path).expect("read shader");
        if name == SCORE_COMMON_FILE {
            assert_eq!(SCORE_COMMON, src, "{name} differs from its include_str!");
            validate(&name, &src);
            continue;
        }
        let kernel = Kernel::ALL
            .iter()
            .find(|k| k.file() == name)
            .unwrap_or_else(|| panic!("{name} has no Kernel entry"));
        let want = if kernel.uses_common() {
            format!("{SCORE_COMMON}\n{src}")
        } else {
            src
        };
        assert_eq!(
            kernel.source(),
            want,
            "{name} differs from its include_str!"
        );
        validate(&name, &want);
        seen += 1;
    }
    assert_eq!(seen, Kernel::ALL.len());
}
