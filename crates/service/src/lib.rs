//! quadtune-service: `quadtune serve`, tuning as a service.
//!
//! - [`job`]: a job request, `optimize`'s options under their flags' names
//!   and a scenario (a built-in suite's name, or inline), checked by the
//!   command line's own code; a job too large for one machine is refused
//!   with a pointer to `quadtune sweep`.
//! - [`db`]: the jobs in SQLite (bundled), each change one transaction;
//!   jobs that were running when a server died are queued again.
//! - [`worker`]: `--workers` threads, each tuning one job at a time on the
//!   rayon pool as `optimize` does, so a job's gain file is `optimize`'s.
//! - [`http`]: the JSON API under `/v1` (axum), its events stream, the
//!   bearer token (every API request needs it once the server has one),
//!   the hosts and ports a request may name, the limits, and the page at
//!   `/`.
//!
//! A server others can reach needs a token: one bound beyond loopback, or
//! one named for a proxy or a DNS name (`allowed_hosts`), refuses to start
//! without it ([`StartError`]).

pub mod db;
pub mod http;
pub mod job;
pub mod worker;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// How a server runs.
#[derive(Debug, Clone)]
pub struct Config {
    /// Where it listens (port 0: any free port).
    pub addr: SocketAddr,
    /// The SQLite file of its jobs.
    pub db: PathBuf,
    /// Jobs run at once.
    pub workers: usize,
    /// The bearer token, if any: then every API request needs it.
    pub token: Option<String>,
    /// Hosts (a name, or a name and port) that requests may name besides
    /// the bound address and `localhost` ([`http::Hosts`]): a name this
    /// server is reached by through DNS or a proxy. Any of them means
    /// others can reach it, so it needs a token.
    pub allowed_hosts: Vec<http::AllowedHost>,
    /// Days an ended job is kept before it is removed (None: for ever).
    pub retain_days: Option<u32>,
}

/// How often the ended jobs past their retention are removed.
const PRUNE_EVERY: std::time::Duration = std::time::Duration::from_secs(600);

/// What can stop a server from starting.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// A non-loopback address without a token.
    #[error("--addr {0}: a server reachable beyond this machine needs --token-file")]
    Exposed(SocketAddr),
    /// A host allowed (a proxy's or a DNS name) without a token: whoever
    /// reaches that name reaches the server.
    #[error(
        "--allow-host {0}: a server reached through a proxy or a DNS name is reachable by others and needs --token-file"
    )]
    Named(http::AllowedHost),
    /// The job store cannot be opened.
    #[error("{}: {source}", path.display())]
    Db {
        /// The file.
        path: PathBuf,
        /// Why.
        source: db::OpenError,
    },
    /// The address cannot be bound, or serving failed.
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// Serves until Ctrl-C or SIGTERM; `ready` gets the address bound.
pub fn serve(config: Config, ready: impl FnOnce(SocketAddr)) -> Result<(), StartError> {
    if config.token.is_none() {
        if !http::is_loopback(&config.addr) {
            return Err(StartError::Exposed(config.addr));
        }
        if let Some(name) = config.allowed_hosts.first() {
            return Err(StartError::Named(name.clone()));
        }
    }
    let db = Arc::new(db::Db::open(&config.db).map_err(|source| StartError::Db {
        path: config.db.clone(),
        source,
    })?);
    let stop = Arc::new(AtomicBool::new(false));
    if let Some(days) = config.retain_days {
        let (db, stop) = (db.clone(), stop.clone());
        std::thread::Builder::new()
            .name("quadtune-retention".into())
            .spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    match db.prune(days) {
                        Ok(0) => {}
                        Ok(n) => eprintln!("quadtune: removed {n} jobs ended over {days} days ago"),
                        Err(e) => eprintln!("quadtune: retention: the job store: {e}"),
                    }
                    std::thread::sleep(PRUNE_EVERY);
                }
            })?;
    }
    let workers = worker::start(db.clone(), config.workers.max(1), stop.clone());
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let stopping = stop.clone();
    let served = runtime.block_on(async move {
        let listener = tokio::net::TcpListener::bind(config.addr).await?;
        let bound = listener.local_addr()?;
        let app = Arc::new(http::App {
            db,
            token: config.token.clone(),
            hosts: http::Hosts::new(bound, &config.allowed_hosts),
            plots: http::Plots::default(),
        });
        ready(bound);
        let (signalled, mut heard) = tokio::sync::watch::channel(false);
        let server = axum::serve(listener, http::router(app)).with_graceful_shutdown(async move {
            shutdown().await;
            // No new job starts; the one running stays `running` and is
            // queued again at the next start.
            stopping.store(true, Ordering::Relaxed);
            let _ = signalled.send(true);
        });
        // An open events stream would hold the graceful end until its job
        // ends: give connections a moment, then go.
        let drained = async move {
            let _ = heard.wait_for(|s| *s).await;
            tokio::time::sleep(std::time::Duration::from_secs(2)).await;
        };
        tokio::select! {
            r = server => r,
            () = drained => Ok(()),
        }
    });
    stop.store(true, Ordering::Relaxed);
    drop(workers);
    Ok(served?)
}

/// Ctrl-C or SIGTERM. A job running then stays `running` in the store and
/// is queued again at the next start.
async fn shutdown() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        if let Ok(mut s) = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        {
            s.recv().await;
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {},
        () = term => {},
    }
}
