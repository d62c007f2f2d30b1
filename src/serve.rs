//! `quadtune serve`: the tuning service (quadtune-service) on an address,
//! its jobs in a SQLite file. Prints `listening on http://ADDR` on stderr
//! once it accepts connections.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, anyhow, bail};
use quadtune_service::http::AllowedHost;

/// Flags of `quadtune serve`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Where to listen (port 0: any free port).
    #[arg(long, default_value = "127.0.0.1:8080", value_name = "HOST:PORT")]
    addr: SocketAddr,
    /// The SQLite file of the jobs (created if missing).
    #[arg(long, default_value = "quadtune.db", value_name = "FILE")]
    db: PathBuf,
    /// Jobs run at once, each on the shared thread pool.
    #[arg(long, default_value_t = 1, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=64))]
    workers: u64,
    /// A file holding the bearer token that every API request then needs
    /// (the page at / does not). Required beyond loopback and with
    /// --allow-host.
    #[arg(long, value_name = "FILE")]
    token_file: Option<PathBuf>,
    /// A host requests may name besides the bound address and localhost at
    /// its port: NAME (at the bound port) or NAME:PORT (a proxy's name and
    /// port), repeatable; others get 421. Needs --token-file.
    #[arg(long = "allow-host", value_name = "NAME[:PORT]")]
    allow_host: Vec<String>,
    /// Days an ended job (done, failed, cancelled) is kept; 0 keeps them
    /// for ever. A `DELETE` removes one at once.
    #[arg(long, default_value_t = 30, value_name = "DAYS", value_parser = clap::value_parser!(u32).range(0..=36500))]
    retain_days: u32,
}

pub fn run(args: &Args) -> Result<ExitCode> {
    let token = match &args.token_file {
        None => None,
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("--token-file: {}: cannot read", path.display()))?;
            let token = text.trim().to_string();
            if token.is_empty() || token.chars().any(char::is_whitespace) {
                bail!(
                    "--token-file: {}: must hold one token, without spaces",
                    path.display()
                );
            }
            Some(token)
        }
    };
    let allowed_hosts = args
        .allow_host
        .iter()
        .map(|given| {
            given
                .parse::<AllowedHost>()
                .map_err(|e| anyhow!("--allow-host {given:?}: {e}"))
        })
        .collect::<Result<Vec<_>>>()?;
    let config = quadtune_service::Config {
        addr: args.addr,
        db: args.db.clone(),
        workers: args.workers as usize,
        token,
        allowed_hosts,
        retain_days: (args.retain_days > 0).then_some(args.retain_days),
    };
    quadtune_service::serve(config, |addr| {
        eprintln!("quadtune: listening on http://{addr}");
    })?;
    Ok(ExitCode::SUCCESS)
}
