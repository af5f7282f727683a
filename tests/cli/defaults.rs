//! Every `[default: …]` that `--help` shows, on every command, against the library's
//! default for that flag: the table below is built from the library's constants, so a CLI
//! default that drifts from the library fails here, and a new flag with a default fails
//! until it has an entry.

use crate::common::{every_command, reefscout, shown_defaults};
use reefscout::embed::EmbedConfig;
use reefscout::experiment::demo::{preset, synthetic_defaults};
use reefscout::score::backend::BackendChoice;
use reefscout::score::bench::{DEFAULT_BACKENDS, DEFAULT_REPS};
use reefscout::score::interop::DEFAULT_CLASSES;
use reefscout::score::ScoreParams;
use reefscout::sim::SimConfig;
use reefscout::site::render::{Headings, RenderSpec};
use reefscout::site::synthetic::{SiteKind, SyntheticSpec, VIT_S_DIM};
use reefscout::store::provenance::Inference;
use reefscout::survey::context::ContextParams;
use reefscout::survey::policy::VEHICLE_POLICY;
use reefscout::survey::scorer::Thresholds;
use reefscout::survey::SurveyParams;
use reefscout::util::choice::Choice;
use std::collections::BTreeMap;

/// A choice's value as `--help` names it.
fn name<T: Choice>(v: T) -> String {
    v.choice_name().to_string()
}

/// A list as it is typed, comma-separated.
fn list<T: ToString>(items: impl IntoIterator<Item = T>) -> String {
    items
        .into_iter()
        .map(|v| v.to_string())
        .collect::<Vec<_>>()
        .join(",")
}

/// (command, flag) → the library's default, as `--help` should show it.
fn library_defaults() -> BTreeMap<(String, String), String> {
    let survey = SurveyParams::default();
    let context = ContextParams::default();
    let sigma = Thresholds::default();
    let seed = SimConfig::DEFAULT_SEED.to_string();
    let backend = name(BackendChoice::default());
    let sigma_text = format!("{},{}", sigma.target(), sigma.context());
    let survey_flags = [
        ("--stuck", name(survey.stuck)),
        ("--k", context.k().to_string()),
        ("--capacity", context.capacity().to_string()),
        ("--tau", context.tau().to_string()),
    ];
    let inference = Inference::default();
    // The demo's flags default to its preset, `experiments/demo.toml`, whose synthetic
    // sites take the library's defaults.
    let demo = synthetic_defaults();
    assert_eq!(
        (demo.dim, demo.grid, demo.patch_side),
        (
            VIT_S_DIM,
            SyntheticSpec::DEFAULT_GRID,
            SyntheticSpec::DEFAULT_PATCH_SIDE
        )
    );
    assert_eq!(demo.kinds, SiteKind::PAPER);
    let mut rows: Vec<(&str, &str, String)> = vec![
        ("demo", "--seed", seed.clone()),
        ("demo", "--trials", preset().trials.to_string()),
        ("demo", "--dim", demo.dim.to_string()),
        ("demo", "--sites", list(demo.kinds.iter().map(|k| k.name()))),
        ("demo", "--backend", backend.clone()),
        ("demo", "--grid", demo.grid.to_string()),
        ("demo", "--patch-side", demo.patch_side.to_string()),
        ("synth", "--seed", seed.clone()),
        ("synth", "--grid", SyntheticSpec::DEFAULT_GRID.to_string()),
        (
            "synth",
            "--site-m",
            SyntheticSpec::DEFAULT_SITE_M.to_string(),
        ),
        (
            "synth",
            "--image-px",
            RenderSpec::DEFAULT_IMAGE_PX.to_string(),
        ),
        (
            "synth",
            "--footprint-cells",
            SyntheticSpec::DEFAULT_FOOTPRINT_CELLS.to_string(),
        ),
        (
            "synth",
            "--jitter-cm",
            RenderSpec::DEFAULT_JITTER_CM.to_string(),
        ),
        (
            "synth",
            "--quality",
            RenderSpec::DEFAULT_JPEG_QUALITY.to_string(),
        ),
        (
            "synth",
            "--thumb-px",
            RenderSpec::DEFAULT_THUMB_PX.to_string(),
        ),
        (
            "synth",
            "--headings",
            Headings::default().name().to_string(),
        ),
        ("embed", "--batch", EmbedConfig::DEFAULT_BATCH.to_string()),
        ("embed", "--size", EmbedConfig::DEFAULT_SIZE.to_string()),
        ("embed", "--runtime", name(inference.runtime)),
        ("embed", "--precision", name(inference.precision)),
        ("simulate", "--trials", SimConfig::PAPER_TRIALS.to_string()),
        ("simulate", "--backend", backend.clone()),
        ("simulate", "--seed", seed.clone()),
        ("simulate", "--sigma", sigma_text.clone()),
        (
            "simulate",
            "--candidates",
            name(reefscout::site::CandidateRule::default()),
        ),
        ("online", "--policy", VEHICLE_POLICY.to_string()),
        ("online", "--seed", seed.clone()),
        ("online", "--trial", usize::default().to_string()),
        ("online", "--sigma", sigma_text.clone()),
        ("online", "--backend", backend.clone()),
        ("score", "--classes", list(DEFAULT_CLASSES)),
        ("score", "--sigma", list(ScoreParams::PAPER_SIGMA)),
        ("score", "--split", ScoreParams::DEFAULT_SPLIT.to_string()),
        ("score", "--backend", backend.clone()),
        ("bench", "--backends", list(DEFAULT_BACKENDS)),
        ("bench", "--reps", DEFAULT_REPS.to_string()),
    ];
    #[cfg(feature = "label")]
    {
        use reefscout::label::LabelConfig;
        let label = LabelConfig::new("site");
        rows.extend([
            ("label", "--port", LabelConfig::DEFAULT_PORT.to_string()),
            ("label", "--host", LabelConfig::DEFAULT_HOST.to_string()),
            ("label", "--sigma", list(label.sigma)),
            ("label", "--backend", name(label.backend)),
            ("label", "--seed", label.seed.to_string()),
            ("label", "--k", label.k.to_string()),
        ]);
    }
    for cmd in ["demo", "simulate", "online"] {
        rows.extend(survey_flags.iter().map(|(f, v)| (cmd, *f, v.clone())));
    }
    let mut table = BTreeMap::new();
    for (cmd, flag, value) in rows {
        let old = table.insert((cmd.to_string(), flag.to_string()), value);
        assert!(old.is_none(), "{cmd} {flag} twice in the table");
    }
    table
}

#[test]
fn every_default_help_shows_is_the_library_default() {
    let mut want = library_defaults();
    let commands = every_command();
    assert!(commands.len() >= 11, "{commands:?}");
    let mut unknown = Vec::new();
    let mut wrong = Vec::new();
    for cmd in &commands {
        let mut args: Vec<&str> = cmd.iter().map(String::as_str).collect();
        args.push("--help");
        let o = reefscout(&args);
        assert!(o.status.success(), "{args:?}");
        let help = String::from_utf8_lossy(&o.stdout).into_owned();
        for (flag, shown) in shown_defaults(&help) {
            let key = (cmd.join(" "), flag);
            match want.remove(&key) {
                None => unknown.push(format!("{} {} [default: {shown}]", key.0, key.1)),
                Some(lib) if lib != shown => wrong.push(format!(
                    "{} {}: --help {shown}, library {lib}",
                    key.0, key.1
                )),
                Some(_) => {}
            }
        }
    }
    assert!(
        unknown.is_empty(),
        "defaults with no entry in the table (add the library's constant): {unknown:#?}"
    );
    assert!(
        wrong.is_empty(),
        "CLI defaults that differ from the library: {wrong:#?}"
    );
    let unseen: Vec<_> = want.keys().collect();
    assert!(
        unseen.is_empty(),
        "table entries --help does not show: {unseen:#?}"
    );
}

#[test]
fn the_table_check_fails_on_a_drifted_default() {
    // The control: the parser of shown defaults sees a value that differs.
    let help = "  --k <K>\n          Context patches, K\n          \n          [default: 24]\n";
    let shown = shown_defaults(help);
    assert_eq!(shown, [("--k".to_string(), "24".to_string())]);
    assert_ne!(shown[0].1, ContextParams::DEFAULT_K.to_string());
}
