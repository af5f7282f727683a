//! `reefscout label`: serves the operator's label page for a site directory on this
//! machine. Parses the flags and calls [`crate::label`].

use super::args::{sigma_default, BackendArgs};
use crate::label::{check_host, runtime, serve, shutdown_signal, LabelConfig, LabelState};
use crate::sim::SimConfig;
use crate::survey::context::ContextParams;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

#[derive(Debug, Clone, clap::Args)]
pub struct LabelArgs {
    /// Site directory (site.toml, cameras.csv, images, embedding store; ground truth is
    /// shown where it has some).
    #[arg(long)]
    pub site: PathBuf,
    /// The species the page opens with (default: the site's first); on a site without
    /// species, it names the target and its clicks file.
    #[arg(long)]
    pub species: Option<String>,
    /// TCP port (0 picks a free one).
    #[arg(long, default_value_t = LabelConfig::DEFAULT_PORT)]
    pub port: u16,
    /// Address to bind. Anything but loopback also needs --allow-remote.
    #[arg(long, default_value = LabelConfig::DEFAULT_HOST)]
    pub host: String,
    /// Allow a --host other than loopback (the page has no authentication).
    #[arg(long)]
    pub allow_remote: bool,
    /// Default thresholds σ_target,σ_context (the page's two sliders move them).
    #[arg(long, value_delimiter = ',', default_value = sigma_default())]
    pub sigma: Vec<f32>,
    #[command(flatten)]
    pub backend: BackendArgs,
    /// Seed of the context sample's per-image order, as `simulate --seed`.
    #[arg(long, default_value_t = SimConfig::DEFAULT_SEED)]
    pub seed: u64,
    /// Patches in the Fixed context sample, as `simulate --k`.
    #[arg(long, default_value_t = ContextParams::DEFAULT_K)]
    pub k: usize,
}

pub fn run(args: &LabelArgs) -> anyhow::Result<()> {
    let ip = check_host(&args.host, args.allow_remote)?;
    let sigma = crate::label::state::check_sigma("--sigma", &args.sigma)?;
    let config = LabelConfig {
        site: args.site.clone(),
        species: args.species.clone(),
        sigma,
        backend: args.backend.backend,
        seed: args.seed,
        k: args.k,
    };
    let state = Arc::new(LabelState::load(config)?);
    if let Some(notice) = &state.notice {
        eprintln!("{notice}");
    }
    let addr = SocketAddr::new(ip, args.port);
    let rt = runtime()?;
    rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .map_err(|e| anyhow::anyhow!("bind {addr}: {e}"))?;
        let bound = listener.local_addr()?;
        let stop = shutdown_signal()?;
        if !ip.is_loopback() {
            eprintln!(
                "warning: serving on {bound}, reachable from other machines; the page has no \
                 authentication"
            );
        }
        println!(
            "reefscout label: site {} ({} images, loaded in {:.1} s) at http://{bound}/ \
             (Ctrl-C stops)",
            state.name(),
            state.names.len(),
            state.load_s
        );
        serve(listener, state, stop).await?;
        println!("reefscout label: stopped");
        anyhow::Ok(())
    })
}
