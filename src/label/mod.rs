//! The operator's label page (`reefscout label`): the one step of the method that needs a
//! person. The operator picks an image of the site, clicks a few patches of the target, sees
//! the one-shot detections over the image and over the whole site at once, and saves the
//! clicks in the format `simulate --exemplars` reads. It opens any site, a new survey without
//! ground truth included, and writes nothing into it but `clicks/`.
//!
//! - [`state`] loads the site and its store once and precomputes what no click changes;
//! - [`images`] sends the site's images in forms a browser shows, and their thumbnails;
//! - [`scoring`] turns a set of clicked patches into the image overlay and the site map,
//!   through the scoring engine and the simulator's context-sample rule;
//! - [`routes`] is the HTTP API and the page's assets (embedded in the binary), on axum;
//! - [`Server`] binds, serves and stops it, from the command line or from a test.

pub mod assets;
pub mod images;
pub mod routes;
pub mod scoring;
pub mod state;

pub use state::{LabelConfig, LabelState};

use crate::{Error, Result};
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::sync::Arc;

/// The largest request body the API reads, in bytes; larger ones get a 413.
pub const BODY_LIMIT: usize = 256 * 1024;

/// The address `--host` names, refused unless it is loopback or `allow_remote` is set.
/// `localhost` means 127.0.0.1.
pub fn check_host(host: &str, allow_remote: bool) -> Result<IpAddr> {
    let ip: IpAddr = if host.eq_ignore_ascii_case("localhost") {
        IpAddr::V4(Ipv4Addr::LOCALHOST)
    } else {
        host.parse()
            .map_err(|_| Error::config("--host", host, "not an IP address"))?
    };
    if !ip.is_loopback() && !allow_remote {
        return Err(Error::config(
            "--host",
            host,
            "not a loopback address; the page has no authentication, so serving other \
             machines also needs --allow-remote",
        ));
    }
    Ok(ip)
}

/// A running label server: its bound address and a way to stop it.
pub struct Server {
    addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<std::io::Result<()>>>,
}

impl Server {
    /// Binds `addr` (port 0 picks a free port) and serves `state` on a background thread
    /// with its own runtime, until [`Server::stop`] or drop.
    pub fn start(state: Arc<LabelState>, addr: SocketAddr) -> Result<Server> {
        let listener = std::net::TcpListener::bind(addr)
            .map_err(|e| Error::io("bind", addr.to_string(), e))?;
        listener
            .set_nonblocking(true)
            .map_err(|e| Error::io("bind", addr.to_string(), e))?;
        let addr = listener
            .local_addr()
            .map_err(|e| Error::io("bind", addr.to_string(), e))?;
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::Builder::new()
            .name("reefscout-label".into())
            .spawn(move || {
                let rt = runtime()?;
                rt.block_on(async move {
                    let listener = tokio::net::TcpListener::from_std(listener)?;
                    serve(listener, state, async {
                        let _ = rx.await;
                    })
                    .await
                })
            })
            .map_err(|e| Error::io("start the server thread for", addr.to_string(), e))?;
        Ok(Server {
            addr,
            stop: Some(tx),
            thread: Some(thread),
        })
    }

    /// The bound address.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The page's URL.
    pub fn url(&self) -> String {
        format!("http://{}/", self.addr)
    }

    /// Stops accepting, lets open requests finish, and joins the server thread.
    pub fn stop(mut self) -> std::io::Result<()> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> std::io::Result<()> {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        match self.thread.take() {
            Some(t) => t
                .join()
                .unwrap_or_else(|_| Err(std::io::Error::other("the label server thread panicked"))),
            None => Ok(()),
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

/// The runtime the server runs on: two workers; scoring itself runs on rayon's pool.
pub fn runtime() -> std::io::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
}

/// Serves the page and the API on `listener` until `shutdown` resolves, then finishes the
/// open requests (axum's graceful shutdown).
pub async fn serve(
    listener: tokio::net::TcpListener,
    state: Arc<LabelState>,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    axum::serve(listener, routes::router(state))
        .with_graceful_shutdown(shutdown)
        .await
}

/// A future that resolves on Ctrl-C (SIGINT) or SIGTERM. The handlers are installed when
/// this is called (inside a runtime), not on first poll, so a signal that arrives as soon as
/// the address is printed still stops the server cleanly.
#[cfg(unix)]
pub fn shutdown_signal() -> std::io::Result<impl std::future::Future<Output = ()> + Send> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut int = signal(SignalKind::interrupt())?;
    let mut term = signal(SignalKind::terminate())?;
    Ok(async move {
        tokio::select! {
            _ = int.recv() => {},
            _ = term.recv() => {},
        }
    })
}

/// A future that resolves on Ctrl-C.
#[cfg(not(unix))]
pub fn shutdown_signal() -> std::io::Result<impl std::future::Future<Output = ()> + Send> {
    Ok(async {
        let _ = tokio::signal::ctrl_c().await;
    })
}
