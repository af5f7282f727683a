//! GDAL's command-line tools as the oracle: found on PATH, or the test skips with a printed
//! reason, except under `CI`, where tools/setup.sh installs them and their absence fails.

use std::path::Path;
use std::process::{Command, Stdio};

/// Whether GDAL's tool `name` (and, where asked, Python's `osgeo`) can run; prints why not.
pub fn have(tools: &[&str], python: bool) -> bool {
    let mut missing: Vec<String> = tools
        .iter()
        .filter(|t| {
            Command::new(t)
                .arg("--version")
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status()
                .map(|s| !s.success())
                .unwrap_or(true)
        })
        .map(|t| t.to_string())
        .collect();
    if python
        && !Command::new("/usr/bin/python3")
            .args(["-c", "from osgeo import gdal"])
            .stderr(Stdio::null())
            .status()
            .map(|s| s.success())
            .unwrap_or(false)
    {
        missing.push("python3-gdal (/usr/bin/python3 -c 'from osgeo import gdal')".into());
    }
    if missing.is_empty() {
        return true;
    }
    let why = format!(
        "GDAL oracle missing: {} (tools/setup.sh installs gdal-bin and python3-gdal)",
        missing.join(", ")
    );
    if std::env::var_os("CI").is_some() {
        panic!("{why}");
    }
    eprintln!("skipped: {why}");
    false
}

/// Runs a tool with `stdin` as input; its stdout, or a panic with its stderr.
pub fn run(tool: &str, args: &[&str], stdin: &str) -> String {
    use std::io::Write;
    let mut child = Command::new(tool)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{tool}: {e}"));
    child
        .stdin
        .take()
        .unwrap()
        .write_all(stdin.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{tool} {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Runs a Python script with the system interpreter (which has GDAL's bindings).
pub fn python(script: &str, args: &[&Path]) {
    let mut cmd = Command::new("/usr/bin/python3");
    cmd.arg("-c").arg(script);
    for a in args {
        cmd.arg(a);
    }
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "python: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Whitespace-separated numbers of each output line.
pub fn rows(text: &str) -> Vec<Vec<f64>> {
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split_whitespace().map(|t| t.parse().unwrap()).collect())
        .collect()
}
