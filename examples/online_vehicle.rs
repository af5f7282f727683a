//! The vehicle's loop in library calls: load a site directory and its store, read the
//! operator's clicks, then repeatedly take the image at the cell the survey names and ask
//! for the next one. Here the "camera" is the site's candidate image of each cell.
//!
//! `cargo run --release --example online_vehicle -- SITE_DIR CLICKS.json [STEPS]`

use reefscout::experiment::online::{OnlineConfig, OnlineSession};
use reefscout::experiment::source::SiteLayout;
use reefscout::score::backend::{make_engine, BackendChoice};
use reefscout::survey::policy::parse_policy;
use reefscout::survey::scorer::Thresholds;
use reefscout::survey::SurveyParams;

fn main() -> reefscout::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let (Some(site), Some(clicks)) = (args.get(1), args.get(2)) else {
        eprintln!("usage: online_vehicle SITE_DIR CLICKS.json [STEPS]");
        std::process::exit(2);
    };
    let steps: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(20);
    let site = SiteLayout::load(site.as_ref())?;
    let (engine, _) = make_engine(BackendChoice::Cpu)?;
    let cfg = OnlineConfig {
        site: site.dir.dir.clone(),
        species: "target".into(),
        exemplars: clicks.into(),
        policy: parse_policy("policy", "target+ec:running")?,
        model: None,
        seed: 0,
        trial: 0,
        start: None,
        thresholds: Thresholds::PAPER,
        survey: SurveyParams::default(),
    };
    let mut session = OnlineSession::new(&site, engine.as_ref(), &cfg)?;
    for _ in 0..steps {
        let cell = session.position();
        let index = site.dir.grid.index(cell);
        let image = &site.dir.cameras[site.dir.candidate[index]].image;
        let line = format!(
            r#"{{"cell":[{},{}],"image":"{image}"}}"#,
            cell.row, cell.col
        );
        let step = session.step_line(&line)?;
        println!(
            "step {:>3} at {:?}: target {:>4}, context {:>4}, pushed {:5} → next {:?}",
            step.step, step.cell, step.target, step.context, step.pushed, step.next
        );
    }
    Ok(())
}
