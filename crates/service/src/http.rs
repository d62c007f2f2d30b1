//! The HTTP API, versioned under `/v1` (axum on tokio), and the page at
//! `/`. When the server has a bearer token, every `/v1` request needs it
//! (one layer over the API, `require_token`), wherever the server is
//! bound and whatever `Host` names it; the page, which holds no job, does
//! not. A request naming another host or port gets 421 first ([`Hosts`]).
//! Errors are JSON: `{"error": the status's reason, "errors": [every
//! FIELD.PATH: reason]}`.

use std::net::SocketAddr;
use std::sync::Arc;

use axum::Router;
use axum::body::Bytes;
use axum::extract::{DefaultBodyLimit, Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use futures_util::stream::{self, Stream};
use quadtune_sim::{Axis, ControlGains};
use quadtune_tune::output::gain_file::GainFile;

use crate::db::{Cancel, Db, IfEnded, JobRow};
use crate::job::JobRequest;

/// Largest request body: a scenario inline fits many times over.
pub const MAX_BODY_BYTES: usize = 1 << 20;

/// Most jobs waiting at once.
pub const MAX_QUEUED: usize = 1000;

/// What the handlers share.
pub struct App {
    /// The job store.
    pub db: Arc<Db>,
    /// The bearer token, if the server has one: then every API request
    /// needs it.
    pub token: Option<String>,
    /// The hosts a request may name.
    pub hosts: Hosts,
    /// Finished jobs' pictures, computed once each.
    pub plots: Plots,
}

/// The pictures of the last [`Plots::KEPT`] (job, axis) pairs asked for,
/// newest last; a finished job's gains never change, so neither do they.
/// At most one set is computed at a time: a flood of GETs waits, it does
/// not fill the blocking pool.
#[derive(Default)]
pub struct Plots {
    kept: std::sync::Mutex<std::collections::VecDeque<PlotSet>>,
    computing: tokio::sync::Mutex<()>,
}

/// One (job, axis) pair's pictures: (file name, SVG).
type PictureSet = Arc<Vec<(std::path::PathBuf, String)>>;

/// A kept set and its (job, axis).
type PlotSet = ((i64, Axis), PictureSet);

impl Plots {
    /// Sets of pictures kept.
    pub const KEPT: usize = 16;

    fn get(&self, key: (i64, Axis)) -> Option<PictureSet> {
        let kept = self.kept.lock().unwrap_or_else(|e| e.into_inner());
        kept.iter().find(|(k, _)| *k == key).map(|(_, v)| v.clone())
    }

    fn put(&self, key: (i64, Axis), set: PictureSet) {
        let mut kept = self.kept.lock().unwrap_or_else(|e| e.into_inner());
        kept.retain(|(k, _)| *k != key);
        if kept.len() == Self::KEPT {
            kept.pop_front();
        }
        kept.push_back((key, set));
    }
}

/// A name requests may give as `Host` and `Origin` besides the bound
/// address and `localhost` (`quadtune serve --allow-host NAME[:PORT]`): a
/// DNS name or a proxy's this server is reached by. Without a port it is
/// allowed at the bound port (or with none given); with one, at that port
/// only, which is how a proxy on another port than the server's is named.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AllowedHost {
    /// The host, lowercase: a DNS name, or an IP address (IPv6 in
    /// brackets) as [`canonical_host`] writes it.
    pub name: String,
    /// The port requests name with it; None: the bound one.
    pub port: Option<u16>,
}

/// Why an `--allow-host` value is not `NAME` or `NAME:PORT`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "{reason}; expected NAME or NAME:PORT (a host name of letters, digits, '-' and '.', or an IP address, IPv6 in brackets; a port 1-65535)"
)]
#[non_exhaustive]
pub struct AllowedHostError {
    /// What is wrong with it.
    pub reason: &'static str,
}

impl std::str::FromStr for AllowedHost {
    type Err = AllowedHostError;

    fn from_str(given: &str) -> Result<Self, Self::Err> {
        let bad = |reason| Err(AllowedHostError { reason });
        if given.is_empty() {
            return bad("it is empty");
        }
        if given.contains('/') {
            return bad("it is a URL, not a host: give its host and port only");
        }
        let (name, port) = if given.starts_with('[') {
            match given.split_once(']') {
                Some((v6, rest)) if rest.is_empty() || rest.starts_with(':') => {
                    if v6[1..].parse::<std::net::Ipv6Addr>().is_err() {
                        return bad("an address in brackets must be an IPv6 address");
                    }
                    (&given[..=v6.len()], rest.strip_prefix(':'))
                }
                _ => {
                    return bad("an IPv6 address in brackets ends at ']', then ':PORT' or nothing");
                }
            }
        } else {
            match given.split_once(':') {
                Some((_, rest)) if rest.contains(':') => {
                    return bad("an IPv6 address goes in brackets, as [::1]:8443");
                }
                Some((name, port)) => (name, Some(port)),
                None => (given, None),
            }
        };
        let valid_name = name.starts_with('[')
            || (!name.is_empty()
                && name.len() <= 253
                && name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '.'));
        if !valid_name {
            return bad("a host name has only letters, digits, '-' and '.'");
        }
        let port = match port {
            None => None,
            Some(p) => match p.parse::<u16>() {
                Ok(n) if n > 0 && p.bytes().all(|b| b.is_ascii_digit()) => Some(n),
                _ => return bad("the port must be a number from 1 to 65535"),
            },
        };
        Ok(AllowedHost {
            name: canonical_host(name),
            port,
        })
    }
}

impl std::fmt::Display for AllowedHost {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.port {
            Some(p) => write!(f, "{}:{p}", self.name),
            None => write!(f, "{}", self.name),
        }
    }
}

/// `host` lowercase, and an IP address as Rust writes it (IPv6 in
/// brackets), so that `[0::1]` and `[::1]` are one host.
pub fn canonical_host(host: &str) -> String {
    let bare = host.trim_start_matches('[').trim_end_matches(']');
    match bare.parse::<std::net::IpAddr>() {
        Ok(std::net::IpAddr::V6(ip)) => format!("[{ip}]"),
        Ok(ip) => ip.to_string(),
        Err(_) => host.to_ascii_lowercase(),
    }
}

/// The `Host` (and `Origin`) a request may name: the bound address (any
/// address literal where it is bound to all of them) and `localhost`, at
/// the bound port, and the [`AllowedHost`]s configured. A page whose DNS
/// name was rebound to this machine sends its own name as `Host`; without
/// this check it would be same-origin with an API that needs no token on
/// loopback (a server without a token).
#[derive(Debug, Clone, PartialEq)]
pub struct Hosts {
    bound: SocketAddr,
    names: Vec<AllowedHost>,
}

impl Hosts {
    /// The hosts of a server bound to `bound` that also answers to `names`.
    pub fn new(bound: SocketAddr, names: &[AllowedHost]) -> Self {
        Hosts {
            bound,
            names: names.to_vec(),
        }
    }

    /// Whether `authority` (`host[:port]`, as a `Host` header gives it)
    /// names this server. A `Host` without a port means its scheme's
    /// default, which it does not say: a name allowed at port 80 or 443
    /// takes it.
    pub fn allows(&self, authority: &str) -> bool {
        self.allows_at(authority, None)
    }

    /// [`Hosts::allows`] for an authority whose missing port means
    /// `default_port` (an `Origin`'s scheme's), when it is known.
    fn allows_at(&self, authority: &str, default_port: Option<u16>) -> bool {
        let (host, port) = split_authority(authority);
        let at_bound = port.is_none_or(|p| p == self.bound.port());
        let host = canonical_host(host);
        let this_machine = match host
            .trim_start_matches('[')
            .trim_end_matches(']')
            .parse::<std::net::IpAddr>()
        {
            Ok(ip) => ip == self.bound.ip() || self.bound.ip().is_unspecified(),
            Err(_) => host == "localhost",
        };
        if this_machine && at_bound {
            return true;
        }
        self.names.iter().any(|n| {
            n.name == host
                && match (n.port, port) {
                    (None, _) => at_bound,
                    (Some(wanted), Some(p)) => wanted == p,
                    (Some(wanted), None) => match default_port {
                        Some(d) => wanted == d,
                        None => wanted == 80 || wanted == 443,
                    },
                }
        })
    }

    /// The 421 of a request whose `Host` or `Origin` names another server.
    fn check(&self, headers: &HeaderMap) -> Result<(), ApiError> {
        let refused = |what: &str, v: &str| {
            ApiError::new(
                StatusCode::MISDIRECTED_REQUEST,
                format!(
                    "{what}: {v:?} is not this server's address or localhost at its port (quadtune serve --allow-host NAME or NAME:PORT allows a name, or a proxy's name and port)"
                ),
            )
        };
        let host = headers.get(header::HOST).and_then(|v| v.to_str().ok());
        match host {
            Some(h) if self.allows(h) => {}
            Some(h) => return Err(refused("Host", h)),
            None => return Err(refused("Host", "")),
        }
        if let Some(origin) = headers.get(header::ORIGIN) {
            let o = origin.to_str().unwrap_or("");
            let allowed = match (o.strip_prefix("http://"), o.strip_prefix("https://")) {
                (Some(a), _) => self.allows_at(a, Some(80)),
                (_, Some(a)) => self.allows_at(a, Some(443)),
                _ => false,
            };
            if !allowed {
                return Err(refused("Origin", o));
            }
        }
        Ok(())
    }
}

/// `host` and `port` of `host[:port]` or `[v6][:port]`; a port that is not
/// a number is given as 0, which no server binds.
fn split_authority(authority: &str) -> (&str, Option<u16>) {
    let port_at = if authority.starts_with('[') {
        authority.find("]:").map(|i| i + 1)
    } else {
        authority.rfind(':')
    };
    match port_at {
        Some(i) => (
            &authority[..i],
            Some(authority[i + 1..].parse().unwrap_or(0)),
        ),
        None => (authority, None),
    }
}

/// Refuses, before any route, a request that names another host.
async fn check_host(
    State(app): State<Arc<App>>,
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    match app.hosts.check(request.headers()) {
        Ok(()) => next.run(request).await,
        Err(e) => e.into_response(),
    }
}

/// An error reply.
struct ApiError(StatusCode, Vec<String>);

impl ApiError {
    fn new(status: StatusCode, message: impl Into<String>) -> Self {
        ApiError(status, vec![message.into()])
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = serde_json::json!({"error": self.0.canonical_reason().unwrap_or("error"), "errors": self.1});
        (self.0, axum::Json(body)).into_response()
    }
}

impl From<rusqlite::Error> for ApiError {
    fn from(e: rusqlite::Error) -> Self {
        ApiError::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("the job store: {e}"),
        )
    }
}

type Reply = Result<Response, ApiError>;

/// Refuses, before any API route, a request without the server's token
/// when it has one.
async fn require_token(
    State(app): State<Arc<App>>,
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    match app.authorize(request.headers()) {
        Ok(()) => next.run(request).await,
        Err(e) => e.into_response(),
    }
}

/// The routes: the page, and the API behind the token.
pub fn router(app: Arc<App>) -> Router {
    let api = Router::new()
        .route("/v1/jobs", get(list).post(submit))
        .route("/v1/jobs/{id}", get(show).delete(remove))
        .route("/v1/jobs/{id}/cancel", axum::routing::post(cancel))
        .route("/v1/jobs/{id}/events", get(events))
        .route("/v1/jobs/{id}/gains", get(gains))
        .route("/v1/jobs/{id}/plots/{name}", get(plot))
        .route("/v1/jobs/{id}/report", get(report))
        .route("/v1/jobs/{id}/export", get(export))
        .route_layer(axum::middleware::from_fn_with_state(
            app.clone(),
            require_token,
        ));
    Router::new()
        .route("/", get(page))
        .merge(api)
        .layer(DefaultBodyLimit::max(MAX_BODY_BYTES))
        .layer(axum::middleware::from_fn_with_state(
            app.clone(),
            check_host,
        ))
        .with_state(app)
}

impl App {
    /// Refuses a request without the token when the server has one.
    fn authorize(&self, headers: &HeaderMap) -> Result<(), ApiError> {
        let Some(token) = &self.token else {
            return Ok(());
        };
        let given = headers
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "));
        match given {
            Some(g) if constant_time_eq(g.as_bytes(), token.as_bytes()) => Ok(()),
            Some(_) => Err(ApiError::new(
                StatusCode::UNAUTHORIZED,
                "wrong bearer token",
            )),
            None => Err(ApiError::new(
                StatusCode::UNAUTHORIZED,
                "this needs the server's token: Authorization: Bearer TOKEN",
            )),
        }
    }

    /// Runs `f` on the store on tokio's blocking pool: SQLite's calls and
    /// fsyncs block, and the async threads are two.
    async fn store<T: Send + 'static>(
        self: &Arc<Self>,
        f: impl FnOnce(&Db) -> rusqlite::Result<T> + Send + 'static,
    ) -> Result<T, ApiError> {
        let app = self.clone();
        tokio::task::spawn_blocking(move || f(&app.db))
            .await
            .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))?
            .map_err(ApiError::from)
    }

    async fn job(self: &Arc<Self>, id: &str) -> Result<JobRow, ApiError> {
        let missing = || ApiError::new(StatusCode::NOT_FOUND, format!("no job {id:?}"));
        let n: i64 = id.parse().map_err(|_| missing())?;
        self.store(move |db| db.get(n)).await?.ok_or_else(missing)
    }
}

/// CPU work of a handler (a request's checks, a tuning's set-up) on
/// tokio's blocking pool.
async fn compute<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> Result<T, ApiError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// A job as `GET /v1/jobs/{id}` shows it: with its request.
fn view(j: &JobRow) -> serde_json::Value {
    let mut v = listed(j, crate::db::asks(&j.request));
    v["request"] = j.request.clone();
    v
}

/// A job as a listing and its event stream show it: what it asks
/// (`asks`: suite, axis, method, budget, seed, structure) instead of its request,
/// which may be a scenario of up to 1 MiB.
fn listed(j: &JobRow, asks: serde_json::Value) -> serde_json::Value {
    serde_json::json!({
        "id": j.id,
        "url": format!("/v1/jobs/{}", j.id),
        "state": j.state,
        "asks": asks,
        "progress": {"rollouts": j.rollouts, "budget": j.budget, "best": j.best, "stopped": j.stopped},
        "created_at": j.created_at,
        "started_at": j.started_at,
        "finished_at": j.finished_at,
        "interrupted": j.interrupted,
        "error": j.error,
        "gains": j.has_gains.then(|| format!("/v1/jobs/{}/gains", j.id)),
    })
}

fn json(status: StatusCode, v: serde_json::Value) -> Response {
    (status, axum::Json(v)).into_response()
}

async fn page() -> Html<&'static str> {
    Html(include_str!("page.html"))
}

async fn submit(State(app): State<Arc<App>>, headers: HeaderMap, body: Bytes) -> Reply {
    // A JSON content type makes a browser ask first (CORS preflight), so a
    // web page cannot submit jobs to a local server behind its user's back.
    let json_body = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| {
            v.split(';')
                .next()
                .is_some_and(|t| t.trim().eq_ignore_ascii_case("application/json"))
        });
    if !json_body {
        return Err(ApiError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "send the job as Content-Type: application/json",
        ));
    }
    let checked = compute(move || {
        let request = JobRequest::parse(&body)?;
        let budget = request.tuning()?.budget();
        Ok::<_, Vec<String>>((request.to_value(), budget))
    })
    .await?;
    let (stored, budget) = checked.map_err(|e| ApiError(StatusCode::BAD_REQUEST, e))?;
    let submitted = app
        .store(move |db| {
            let Some(id) = db.submit(&stored, budget, MAX_QUEUED)? else {
                return Ok(None);
            };
            Ok(db.get(id)?.map(|job| (id, job)))
        })
        .await?;
    let (id, job) = submitted.ok_or_else(|| {
        ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            format!("{MAX_QUEUED} jobs are queued already; submit again later"),
        )
    })?;
    let mut reply = json(StatusCode::CREATED, view(&job));
    let location = format!("/v1/jobs/{id}").parse().expect("a header value");
    reply.headers_mut().insert(header::LOCATION, location);
    Ok(reply)
}

/// `GET /v1/jobs`'s page: `limit` jobs (default 50, at most
/// [`crate::db::MAX_PAGE`]) numbered below `before`, newest first.
#[derive(serde::Deserialize)]
struct Page {
    before: Option<i64>,
    limit: Option<usize>,
}

async fn list(State(app): State<Arc<App>>, Query(page): Query<Page>) -> Reply {
    let limit = page.limit.unwrap_or(50).clamp(1, crate::db::MAX_PAGE);
    let rows = app.store(move |db| db.list(page.before, limit)).await?;
    let next = (rows.len() == limit)
        .then(|| {
            rows.last()
                .map(|j| format!("/v1/jobs?before={}&limit={limit}", j.id))
        })
        .flatten();
    let jobs: Vec<serde_json::Value> = rows.iter().map(|j| listed(j, j.request.clone())).collect();
    Ok(json(
        StatusCode::OK,
        serde_json::json!({ "jobs": jobs, "next": next }),
    ))
}

async fn show(State(app): State<Arc<App>>, Path(id): Path<String>) -> Reply {
    Ok(json(StatusCode::OK, view(&app.job(&id).await?)))
}

/// `DELETE`: cancels a queued or running job (202), or removes an ended
/// one (200).
async fn remove(app: State<Arc<App>>, id: Path<String>) -> Reply {
    cancel_or(app, id, IfEnded::Remove).await
}

/// `POST .../cancel`: cancels a queued or running job (202); an ended one
/// is left as it is (409), so that a cancel which arrives just after the
/// job ended cannot delete its gains.
async fn cancel(app: State<Arc<App>>, id: Path<String>) -> Reply {
    cancel_or(app, id, IfEnded::Keep).await
}

async fn cancel_or(State(app): State<Arc<App>>, Path(id): Path<String>, ended: IfEnded) -> Reply {
    let job = app.job(&id).await?;
    let n = job.id;
    match app.store(move |db| db.cancel(n, ended)).await? {
        Cancel::Dequeued | Cancel::Running => {
            let job = app.job(&id).await?;
            Ok(json(StatusCode::ACCEPTED, view(&job)))
        }
        Cancel::Removed => Ok(json(
            StatusCode::OK,
            serde_json::json!({"id": n, "removed": true, "state": job.state}),
        )),
        Cancel::Ended => Err(ApiError::new(
            StatusCode::CONFLICT,
            format!("job {n} has ended ({}): nothing to cancel", job.state),
        )),
        Cancel::Missing => Err(ApiError::new(
            StatusCode::NOT_FOUND,
            format!("no job {id:?}"),
        )),
    }
}

async fn gains(State(app): State<Arc<App>>, Path(id): Path<String>) -> Reply {
    let job = app.job(&id).await?;
    let n = job.id;
    match app.store(move |db| db.gains(n)).await? {
        Some(text) => Ok(([(header::CONTENT_TYPE, "application/json")], text).into_response()),
        None => Err(no_gain_file(&job)),
    }
}

/// The tuning a stored job asked for (checked when it was submitted).
fn tuning_of(job: &JobRow) -> Result<quadtune_tune::request::TuningRequest, ApiError> {
    JobRequest::from_value(job.request.clone())
        .and_then(|r| r.tuning())
        .map_err(|e| ApiError(StatusCode::INTERNAL_SERVER_ERROR, e))
}

/// The 409 of a job that has not finished with a gain file.
fn no_gain_file(job: &JobRow) -> ApiError {
    ApiError::new(
        StatusCode::CONFLICT,
        format!("job {} has no gain file yet ({})", job.id, job.state),
    )
}

/// A finished job's gain file, read back.
async fn gain_file(app: &Arc<App>, job: &JobRow) -> Result<GainFile, ApiError> {
    let n = job.id;
    let text = app
        .store(move |db| db.gains(n))
        .await?
        .ok_or_else(|| no_gain_file(job))?;
    GainFile::from_json(&text, std::path::Path::new("gains"))
        .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))
}

/// The tuned-vs-paper table of a finished job: per axis the tuned and paper
/// costs on the same cases and draws, their ratio, and the penalties and Ms
/// beside them.
async fn report(State(app): State<Arc<App>>, Path(id): Path<String>) -> Reply {
    let job = app.job(&id).await?;
    let file = gain_file(&app, &job).await?;
    let score = file.score.as_ref().ok_or_else(|| {
        ApiError::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "the gain file has no scores",
        )
    })?;
    let rows: Vec<serde_json::Value> = score
        .axes
        .iter()
        .map(|(axis, s)| {
            serde_json::json!({
                "axis": axis,
                "tuned": s.tuned,
                "cost": s.cost,
                "paper_cost": s.paper_cost,
                "ratio": s.ratio,
                "penalty": s.penalty,
                "paper_penalty": s.paper_penalty,
                "ms": s.ms,
                "paper_ms": s.paper_ms,
            })
        })
        .collect();
    Ok(json(
        StatusCode::OK,
        serde_json::json!({"job": job.id, "draws": score.draws, "axes": rows}),
    ))
}

/// `?format=` of `/export`.
#[derive(serde::Deserialize)]
struct Format {
    format: String,
}

/// A finished cascade job's gains as PX4 (`.params`) or ArduPilot
/// (`.parm`) parameters, as `quadtune export` writes them.
async fn export(
    State(app): State<Arc<App>>,
    Path(id): Path<String>,
    Query(q): Query<Format>,
) -> Reply {
    let job = app.job(&id).await?;
    let file = gain_file(&app, &job).await?;
    let ControlGains::Cascade(gains) = file.axes else {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            format!(
                "job {}: structure pid: PX4 and ArduPilot fly a cascade (angle P, then a rate PID), so one-loop gains have no parameters to go to; submit the job with \"structure\": \"cascade\"",
                job.id
            ),
        ));
    };
    let stored = job.clone();
    let tuning = compute(move || tuning_of(&stored)).await??;
    let vehicle = &tuning.scenario.vehicle;
    let comment = format!(
        "quadtune {} export of job {} for {} (scenario {})",
        env!("CARGO_PKG_VERSION"),
        job.id,
        q.format,
        tuning.scenario.name
    );
    let refused = |e: String| ApiError::new(StatusCode::CONFLICT, e);
    let text = match q.format.as_str() {
        "px4" => {
            let e = quadtune_px4::export(&gains, vehicle, &tuning.scenario.controller)
                .map_err(refused)?;
            quadtune_px4::ParamFile::of(&e.params).to_text(&comment)
        }
        "ardupilot" => {
            let e = quadtune_ardupilot::export(&gains, vehicle, &tuning.scenario.controller)
                .map_err(refused)?;
            quadtune_ardupilot::ParmFile::of(&e.params).to_text(&comment)
        }
        other => {
            return Err(ApiError::new(
                StatusCode::BAD_REQUEST,
                format!("format: expected px4 or ardupilot, got {other:?}"),
            ));
        }
    };
    Ok(([(header::CONTENT_TYPE, "text/plain; charset=utf-8")], text).into_response())
}

/// The pictures of finished `job`'s `axis`, computed on the blocking pool
/// once (the first of several requests computes, the others wait and read
/// what it kept) and kept in [`App::plots`].
async fn computed_pictures(
    app: &Arc<App>,
    job: JobRow,
    axis: Axis,
) -> Result<PictureSet, ApiError> {
    let key = (job.id, axis);
    let _one = app.plots.computing.lock().await;
    if let Some(p) = app.plots.get(key) {
        return Ok(p);
    }
    let file = gain_file(app, &job).await?;
    let computed = tokio::task::spawn_blocking(move || {
        let tuning = tuning_of(&job).map_err(|e| quadtune_tune::Error::Content(e.1.join("; ")))?;
        let log = file
            .convergence
            .as_ref()
            .and_then(|c| c.get(&axis))
            .cloned();
        quadtune_tune::output::report::pictures(
            "job",
            &tuning.scenario,
            &tuning.settings,
            (
                quadtune_tune::output::report::baseline_label(&tuning.scenario),
                &tuning.scenario.baseline(),
            ),
            ("tuned", &file.axes),
            axis,
            log.as_deref(),
        )
    })
    .await
    .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))?
    .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()))?;
    let computed = Arc::new(computed);
    app.plots.put(key, computed.clone());
    Ok(computed)
}

/// `AXIS-KIND.svg` of a finished job: its tuned response beside the
/// paper gains' (step, motors, envelope, gust, convergence).
async fn plot(State(app): State<Arc<App>>, Path((id, name)): Path<(String, String)>) -> Reply {
    let job = app.job(&id).await?;
    if !job.has_gains {
        return Err(no_gain_file(&job));
    }
    let missing = || ApiError::new(StatusCode::NOT_FOUND, format!("no picture {name:?}"));
    let stem = name.strip_suffix(".svg").ok_or_else(missing)?;
    let (axis_name, _) = stem.split_once('-').ok_or_else(missing)?;
    let axis = Axis::from_name(axis_name).ok_or_else(missing)?;
    let pictures = match app.plots.get((job.id, axis)) {
        Some(p) => p,
        None => computed_pictures(&app, job, axis).await?,
    };
    let wanted = format!("job-{stem}.svg");
    let (_, svg) = pictures
        .iter()
        .find(|(p, _)| p.to_string_lossy() == wanted)
        .ok_or_else(missing)?;
    Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg.clone()).into_response())
}

/// Server-Sent Events: the job as a listing shows it each time it changes
/// (`progress`), then its final state (`end`). The store sends each change
/// once to every stream ([`Db::changes`]); a stream reads the store only to
/// start and when it has fallen behind.
async fn events(
    State(app): State<Arc<App>>,
    Path(id): Path<String>,
) -> Result<Sse<impl Stream<Item = Result<Event, std::convert::Infallible>>>, ApiError> {
    use tokio::sync::broadcast::error::RecvError;
    // Listening before the first read: no change falls between the two.
    let changes = app.db.changes();
    let job = app.job(&id).await?;
    let event = |job: &JobRow| {
        let v = listed(job, crate::db::asks(&job.request));
        let terminal = !matches!(job.state.as_str(), "queued" | "running");
        let kind = if terminal { "end" } else { "progress" };
        (
            Event::default().event(kind).data(v.to_string()),
            v,
            terminal,
        )
    };
    let first = event(&job);
    let start = (
        app,
        job.id,
        changes,
        Some(first),
        None::<serde_json::Value>,
        false,
    );
    let stream = stream::unfold(
        start,
        move |(app, id, mut changes, pending, last, ended)| async move {
            if ended {
                return None;
            }
            let mut pending = pending;
            loop {
                if let Some((e, v, terminal)) = pending.take()
                    && (terminal || last.as_ref() != Some(&v))
                {
                    return Some((Ok(e), (app, id, changes, None, Some(v), terminal)));
                }
                let row = match changes.recv().await {
                    Ok(row) if row.id == id => Some(row),
                    Ok(_) => None,
                    Err(RecvError::Lagged(_)) => {
                        app.store(move |db| db.get(id)).await.ok()?.map(Arc::new)
                    }
                    Err(RecvError::Closed) => return None,
                };
                pending = row.map(|r| event(&r));
            }
        },
    );
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()))
}

/// Whether `addr` is reachable only from this machine.
pub fn is_loopback(addr: &SocketAddr) -> bool {
    addr.ip().is_loopback()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_host_is_the_bound_address_localhost_or_a_name_allowed() {
        let loopback = Hosts::new(
            "127.0.0.1:8080".parse().unwrap(),
            &["Tuner.Lab".parse().unwrap()],
        );
        for ok in [
            "127.0.0.1:8080",
            "127.0.0.1",
            "localhost:8080",
            "LOCALHOST",
            "tuner.lab:8080",
        ] {
            assert!(loopback.allows(ok), "{ok}");
        }
        for bad in [
            "evil.example:8080",
            "evil.example",
            "127.0.0.1:8081",
            "10.0.0.2:8080",
            "localhost:x",
            "localhost.evil.example",
            "",
        ] {
            assert!(!loopback.allows(bad), "{bad}");
        }
        let v6 = Hosts::new("[::1]:9000".parse().unwrap(), &[]);
        assert!(v6.allows("[::1]:9000") && v6.allows("[::1]"));
        assert!(!v6.allows("[::2]:9000") && !v6.allows("[::1]:9001"));
        // Bound to every address: any address literal, but still no name.
        let all = Hosts::new("0.0.0.0:8080".parse().unwrap(), &[]);
        assert!(all.allows("192.168.1.20:8080") && !all.allows("evil.example:8080"));
    }

    fn headers(pairs: &[(header::HeaderName, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.insert(k, v.parse().unwrap());
        }
        h
    }

    #[test]
    fn an_allowed_host_is_a_name_or_a_name_and_port() {
        let parsed = |s: &str| s.parse::<AllowedHost>().unwrap();
        let host = |name: &str, port| AllowedHost {
            name: name.into(),
            port,
        };
        assert_eq!(parsed("Tuner.Example.com"), host("tuner.example.com", None));
        assert_eq!(
            parsed("tuner.example.com:8443"),
            host("tuner.example.com", Some(8443))
        );
        assert_eq!(parsed("10.0.0.5:443"), host("10.0.0.5", Some(443)));
        assert_eq!(parsed("[0::1]:8443"), host("[::1]", Some(8443)));
        assert_eq!(parsed("[::1]"), host("[::1]", None));
        assert_eq!(
            parsed("tuner.example.com:8443").to_string(),
            "tuner.example.com:8443"
        );
        for bad in [
            "",
            ":8443",
            "tuner.example.com:",
            "tuner.example.com:0",
            "tuner.example.com:65536",
            "tuner.example.com:+8443",
            "tuner.example.com:https",
            "https://tuner.example.com",
            "tuner.example.com/",
            "tuner example.com",
            "::1",
            "[::1",
            "[tuner]:8443",
            "[::1]8443",
        ] {
            let e = bad.parse::<AllowedHost>().unwrap_err();
            assert!(e.to_string().contains("NAME:PORT"), "{bad:?}: {e}");
        }
    }

    /// Issue 41, finding 8: a proxy on another port than the server's
    /// (https://tuner.example.com:8443 in front of 127.0.0.1:8000) is
    /// named with its port; the name alone is at the bound port.
    #[test]
    fn a_proxy_is_allowed_at_its_own_port_and_no_other() {
        let proxied = Hosts::new(
            "127.0.0.1:8000".parse().unwrap(),
            &["tuner.example.com:8443".parse().unwrap()],
        );
        let check = |host: &str, origin: &str| {
            proxied
                .check(&headers(&[(header::HOST, host), (header::ORIGIN, origin)]))
                .map_err(|e| e.0)
        };
        assert_eq!(
            check("tuner.example.com:8443", "https://tuner.example.com:8443"),
            Ok(())
        );
        assert_eq!(check("localhost:8000", "http://localhost:8000"), Ok(()));
        for (host, origin) in [
            ("tuner.example.com:8000", "https://tuner.example.com:8443"),
            ("tuner.example.com", "https://tuner.example.com:8443"),
            ("tuner.example.com:8443", "https://tuner.example.com"),
            ("tuner.example.com:8443", "https://tuner.example.com:8444"),
            ("localhost:8443", "https://tuner.example.com:8443"),
        ] {
            assert_eq!(
                check(host, origin),
                Err(StatusCode::MISDIRECTED_REQUEST),
                "{host} {origin}"
            );
        }
        // A proxy on 443: browsers leave the default port out of both.
        let on_443 = Hosts::new(
            "127.0.0.1:8000".parse().unwrap(),
            &["tuner.example.com:443".parse().unwrap()],
        );
        assert!(on_443.allows("tuner.example.com") && on_443.allows("tuner.example.com:443"));
        assert!(on_443.allows_at("tuner.example.com", Some(443)));
        assert!(
            !on_443.allows_at("tuner.example.com", Some(80)),
            "http://, port 80"
        );
        // The name alone: the bound port, or none.
        let named = Hosts::new(
            "127.0.0.1:8000".parse().unwrap(),
            &["tuner.example.com".parse().unwrap()],
        );
        assert!(named.allows("tuner.example.com:8000") && named.allows("tuner.example.com"));
        assert!(!named.allows("tuner.example.com:8443"));
        // An address allowed by name, as a proxy addressed by IP gives it.
        let by_ip = Hosts::new(
            "127.0.0.1:8000".parse().unwrap(),
            &[
                "[::1]:8443".parse().unwrap(),
                "10.0.0.5:8443".parse().unwrap(),
            ],
        );
        assert!(by_ip.allows("[0:0::1]:8443") && by_ip.allows("10.0.0.5:8443"));
        assert!(!by_ip.allows("10.0.0.5:8000") && !by_ip.allows("[::1]:8000"));
    }

    #[test]
    fn an_origin_must_name_an_allowed_host_too() {
        let hosts = Hosts::new("127.0.0.1:8080".parse().unwrap(), &[]);
        let ok = headers(&[
            (header::HOST, "localhost:8080"),
            (header::ORIGIN, "http://localhost:8080"),
        ]);
        assert!(hosts.check(&ok).is_ok());
        let rebound = headers(&[(header::HOST, "evil.example:8080")]);
        assert_eq!(
            hosts.check(&rebound).unwrap_err().0,
            StatusCode::MISDIRECTED_REQUEST
        );
        let cross = headers(&[
            (header::HOST, "localhost:8080"),
            (header::ORIGIN, "http://evil.example"),
        ]);
        assert_eq!(
            hosts.check(&cross).unwrap_err().0,
            StatusCode::MISDIRECTED_REQUEST
        );
        let null = headers(&[(header::HOST, "localhost:8080"), (header::ORIGIN, "null")]);
        assert!(hosts.check(&null).is_err());
        assert!(hosts.check(&HeaderMap::new()).is_err(), "no Host");
    }
}
