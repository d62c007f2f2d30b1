//! `quadtune serve` against a real HTTP client (ureq) on a loopback
//! ephemeral port: a job is submitted, watched and its gain file fetched,
//! equal to `optimize`'s; a server SIGKILLed mid-job finishes it after a
//! restart with the same gains; 50 concurrent submissions all finish once
//! each; a cancelled job keeps its best gains, marked interrupted; bad
//! requests get the right 4xx and a message.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::util::repo;

/// A running server; killed when dropped.
struct Server {
    child: Child,
    base: String,
}

impl Server {
    fn start(db: &Path, workers: u32, token_file: Option<&Path>) -> Server {
        let mut args = vec!["--workers".to_string(), workers.to_string()];
        if let Some(t) = token_file {
            args.extend(["--token-file".to_string(), t.display().to_string()]);
        }
        Server::start_with(db, &args)
    }

    /// A server on a loopback ephemeral port with these flags besides.
    fn start_with(db: &Path, args: &[String]) -> Server {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_quadtune"));
        cmd.args(["serve", "--addr", "127.0.0.1:0"])
            .arg("--db")
            .arg(db)
            .args(args)
            .stderr(Stdio::piped());
        let mut child = cmd.spawn().unwrap();
        let mut stderr = BufReader::new(child.stderr.take().unwrap());
        let mut line = String::new();
        stderr.read_line(&mut line).unwrap();
        let base = line
            .trim()
            .strip_prefix("quadtune: listening on ")
            .unwrap_or_else(|| panic!("not a start line: {line:?}"))
            .to_string();
        // Keep draining stderr so that the server never blocks on it.
        std::thread::spawn(move || for _ in stderr.lines() {});
        Server { child, base }
    }

    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn agent() -> ureq::Agent {
    ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(Duration::from_secs(120)))
        .build()
        .into()
}

/// (status, body as JSON, or as a string when it is not JSON).
fn reply(r: Result<ureq::http::Response<ureq::Body>, ureq::Error>) -> (u16, Value) {
    let mut r = r.unwrap();
    let status = r.status().as_u16();
    let text = r.body_mut().read_to_string().unwrap();
    (
        status,
        serde_json::from_str(&text).unwrap_or(Value::String(text)),
    )
}

fn post(s: &Server, body: &str, token: Option<&str>) -> (u16, Value) {
    let mut req = agent()
        .post(&s.url("/v1/jobs"))
        .header("Content-Type", "application/json");
    if let Some(t) = token {
        req = req.header("Authorization", &format!("Bearer {t}"));
    }
    reply(req.send(body))
}

/// Whether a line of a search's log is a run's end ("nm restart 2: Solver
/// converged"), not a stage's start or a note ("cmaes design of 25 points:
/// best 3.1", "took pitch's gains: ...").
fn is_run(line: &str) -> bool {
    let name = line.split(": ").next().unwrap_or("");
    line.contains(": ")
        && ["pso ", "nm polish ", "nm restart ", "cmaes "]
            .iter()
            .any(|p| name.starts_with(p))
        && !name.starts_with("cmaes design of")
}

fn get(s: &Server, path: &str) -> (u16, Value) {
    get_as(s, path, None)
}

/// A GET with the bearer token when there is one.
fn get_as(s: &Server, path: &str, token: Option<&str>) -> (u16, Value) {
    let mut req = agent().get(&s.url(path));
    if let Some(t) = token {
        req = req.header("Authorization", &format!("Bearer {t}"));
    }
    reply(req.call())
}

/// A request written by hand, as a proxy forwards it: `head` is the
/// request line's method and path, `headers` include `Host` (which ureq
/// would take from the URL). (status, body); the connection is closed.
fn raw(s: &Server, head: &str, headers: &[(&str, &str)], body: &str) -> (u16, String) {
    let mut tcp = std::net::TcpStream::connect(s.base.trim_start_matches("http://")).unwrap();
    tcp.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let mut request = format!("{head} HTTP/1.1\r\n");
    for (k, v) in headers {
        request.push_str(&format!("{k}: {v}\r\n"));
    }
    request.push_str(&format!(
        "Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    ));
    std::io::Write::write_all(&mut tcp, request.as_bytes()).unwrap();
    let mut reply = String::new();
    std::io::Read::read_to_string(&mut tcp, &mut reply).unwrap();
    let status = reply
        .strip_prefix("HTTP/1.1 ")
        .and_then(|r| r.get(..3))
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("not an HTTP reply: {reply:?}"));
    let body = reply.split_once("\r\n\r\n").map_or("", |(_, b)| b);
    (status, body.to_string())
}

/// Polls job `id` until `done(job)` holds, for at most `secs`.
fn wait_for(s: &Server, id: i64, secs: u64, done: impl Fn(&Value) -> bool) -> Value {
    wait_for_as(s, id, secs, None, done)
}

/// [`wait_for`] with the bearer token.
fn wait_for_as(
    s: &Server,
    id: i64,
    secs: u64,
    token: Option<&str>,
    done: impl Fn(&Value) -> bool,
) -> Value {
    let start = Instant::now();
    loop {
        let (status, job) = get_as(s, &format!("/v1/jobs/{id}"), token);
        assert_eq!(status, 200, "{job}");
        if done(&job) {
            return job;
        }
        assert!(start.elapsed().as_secs() < secs, "job {id} stuck: {job}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The `axes` of the gain file `optimize` writes for these flags.
/// Submits a flight-suite job long enough to be watched and cancelled
/// (200,000 rollouts); returns its id.
fn submit_long_job(s: &Server) -> i64 {
    let body = r#"{"scenario": "flight", "axis": "all", "budget": 200000}"#;
    let (status, job) = post(s, body, None);
    assert_eq!(status, 201, "{job}");
    job["id"].as_i64().unwrap()
}

fn optimize_axes(dir: &Path, flags: &[&str]) -> String {
    let out = dir.join(format!(
        "cli-{}.json",
        flags.join("_").replace(['/', '.'], "")
    ));
    let status = Command::new(env!("CARGO_BIN_EXE_quadtune"))
        .arg("optimize")
        .args(flags)
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let file: Value = serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap();
    file["axes"].to_string()
}

fn axes_of(gain_file: &Value) -> String {
    gain_file["axes"].to_string()
}

#[test]
fn a_job_is_submitted_watched_and_fetched_as_optimize_writes_it() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(&dir.path().join("q.db"), 1, None);
    let body =
        r#"{"scenario": "paper", "axis": "roll", "method": "pso+nm", "budget": 200, "seed": 5}"#;
    let (status, job) = post(&s, body, None);
    assert_eq!(status, 201, "{job}");
    let id = job["id"].as_i64().unwrap();
    assert_eq!(job["url"], format!("/v1/jobs/{id}"));

    // The events: progress while it runs, then its end.
    let mut events = agent()
        .get(&s.url(&format!("/v1/jobs/{id}/events")))
        .call()
        .unwrap();
    assert_eq!(events.status().as_u16(), 200);
    let reader = BufReader::new(events.body_mut().as_reader());
    let mut kinds = Vec::new();
    let mut last = Value::Null;
    for line in reader.lines() {
        let line = line.unwrap();
        if let Some(kind) = line.strip_prefix("event: ") {
            kinds.push(kind.to_string());
        } else if let Some(data) = line.strip_prefix("data: ") {
            last = serde_json::from_str(data).unwrap();
            if kinds.last().map(String::as_str) == Some("end") {
                break;
            }
        }
    }
    assert_eq!(kinds.last().map(String::as_str), Some("end"), "{kinds:?}");
    assert!(kinds.iter().any(|k| k == "progress"), "{kinds:?}");
    assert_eq!(last["state"], "done", "{last}");
    assert!(last["progress"]["rollouts"].as_i64().unwrap() > 0);

    let (status, file) = get(&s, &format!("/v1/jobs/{id}/gains"));
    assert_eq!(status, 200);
    // Why it stopped, as the search's own log says of its last run.
    let log = file["provenance"]["searches"]["roll"]["termination"]
        .as_array()
        .unwrap();
    let last_run = log
        .iter()
        .filter_map(Value::as_str)
        .rfind(|e| is_run(e))
        .unwrap();
    let why = if last_run.ends_with("rollout budget spent") {
        "budget"
    } else {
        "converged"
    };
    assert_eq!(last["progress"]["stopped"], why, "{last_run}");
    let paper = repo().join("scenarios/paper.json");
    let cli = optimize_axes(
        dir.path(),
        &[
            "--scenario",
            paper.to_str().unwrap(),
            "--axis",
            "roll",
            "--method",
            "pso+nm",
            "--budget",
            "200",
            "--seed",
            "5",
        ],
    );
    assert_eq!(axes_of(&file), cli, "the service's gains are optimize's");

    let (status, list) = get(&s, "/v1/jobs");
    assert_eq!(status, 200);
    assert_eq!(list["jobs"][0]["id"], id);
    let (status, svg) = get(&s, &format!("/v1/jobs/{id}/plots/roll-step.svg"));
    assert_eq!(status, 200);
    assert!(svg.as_str().unwrap().contains("<svg"));
    let (status, page) = get(&s, "/");
    assert_eq!(status, 200);
    assert!(page.as_str().unwrap().contains(r#"<form id="submit""#));
}

#[test]
fn a_server_killed_mid_job_finishes_it_after_a_restart_with_the_same_gains() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("q.db");
    let body = r#"{"scenario": "flight", "axis": "roll", "budget": 6000, "seed": 5}"#;
    let id = {
        let s = Server::start(&db, 1, None);
        let (status, job) = post(&s, body, None);
        assert_eq!(status, 201, "{job}");
        let id = job["id"].as_i64().unwrap();
        let job = wait_for(&s, id, 60, |j| {
            j["state"] != "queued" && j["progress"]["rollouts"].as_i64() > Some(0)
        });
        assert_eq!(job["state"], "running", "killed mid-job, not after: {job}");
        id
        // Dropped here: SIGKILL.
    };
    let s = Server::start(&db, 1, None);
    let job = wait_for(&s, id, 120, |j| j["state"] == "done");
    assert_eq!(job["interrupted"], false);
    let (_, file) = get(&s, &format!("/v1/jobs/{id}/gains"));
    let cli = optimize_axes(
        dir.path(),
        &["--axis", "roll", "--budget", "6000", "--seed", "5"],
    );
    assert_eq!(axes_of(&file), cli);
    let (_, list) = get(&s, "/v1/jobs");
    assert_eq!(
        list["jobs"].as_array().unwrap().len(),
        1,
        "no job lost or doubled"
    );
}

#[test]
fn fifty_concurrent_submissions_all_finish_once_each() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(&dir.path().join("q.db"), 2, None);
    let ids: Vec<i64> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..50)
            .map(|i| {
                let s = &s;
                scope.spawn(move || {
                    let body =
                        json!({"scenario": "paper", "axis": "roll", "budget": 20, "seed": i});
                    let (status, job) = post(s, &body.to_string(), None);
                    assert_eq!(status, 201, "{job}");
                    job["id"].as_i64().unwrap()
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let mut unique = ids.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), 50, "{ids:?}");
    for &id in &ids {
        let job = wait_for(&s, id, 120, |j| {
            j["state"] != "queued" && j["state"] != "running"
        });
        assert_eq!(job["state"], "done", "{job}");
    }
    // The listing comes in pages, newest first, each job with what it
    // asks and not its request body.
    let mut page = "/v1/jobs?limit=20".to_string();
    let mut jobs: Vec<Value> = Vec::new();
    let mut pages = 0;
    loop {
        let (status, list) = get(&s, &page);
        assert_eq!(status, 200, "{list}");
        pages += 1;
        let rows = list["jobs"].as_array().unwrap();
        assert!(rows.len() <= 20);
        jobs.extend(rows.iter().cloned());
        match list["next"].as_str() {
            Some(next) => page = next.to_string(),
            None => break,
        }
    }
    assert_eq!(pages, 3, "20 + 20 + 10");
    let mut listed: Vec<i64> = jobs.iter().map(|j| j["id"].as_i64().unwrap()).collect();
    assert!(
        listed.windows(2).all(|w| w[0] > w[1]),
        "newest first: {listed:?}"
    );
    listed.sort();
    assert_eq!(listed, unique, "every job once");
    assert!(
        jobs.iter().all(|j| j.get("request").is_none()),
        "no bodies in a listing"
    );
    let seeds: std::collections::BTreeSet<i64> = jobs
        .iter()
        .map(|j| j["asks"]["seed"].as_i64().unwrap())
        .collect();
    assert_eq!(seeds.len(), 50, "each submission its own job");
    assert_eq!(jobs[0]["asks"]["scenario"], "paper");
    // A finished job is removed by a DELETE; its row and gains go.
    let gone = ids[0];
    let (status, v) = reply(agent().delete(&s.url(&format!("/v1/jobs/{gone}"))).call());
    assert_eq!((status, &v["removed"]), (200, &json!(true)), "{v}");
    assert_eq!(get(&s, &format!("/v1/jobs/{gone}")).0, 404);
    assert_eq!(get(&s, &format!("/v1/jobs/{gone}/gains")).0, 404);
    assert_eq!(
        get(&s, "/v1/jobs?limit=200").1["jobs"]
            .as_array()
            .unwrap()
            .len(),
        49
    );
}

/// A hundred open event streams and a running job: each change is sent to
/// every stream once, and the API still answers promptly (issue 28: the
/// store's calls run off the two async threads, and no stream polls it).
#[test]
fn a_hundred_open_streams_leave_the_api_responsive() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(&dir.path().join("q.db"), 1, None);
    let id = submit_long_job(&s);
    wait_for(&s, id, 60, |j| j["state"] == "running");
    let address = s.base.trim_start_matches("http://").to_string();
    let streams: Vec<BufReader<std::net::TcpStream>> = (0..100)
        .map(|_| {
            let mut tcp = std::net::TcpStream::connect(&address).unwrap();
            tcp.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
            let head = format!(
                "GET /v1/jobs/{id}/events HTTP/1.1\r\nHost: localhost\r\nAccept: text/event-stream\r\n\r\n"
            );
            std::io::Write::write_all(&mut tcp, head.as_bytes()).unwrap();
            BufReader::new(tcp)
        })
        .collect();
    // Every stream is open and has its first event.
    let mut streams = streams;
    for r in &mut streams {
        let mut line = String::new();
        r.read_line(&mut line).unwrap();
        assert!(line.starts_with("HTTP/1.1 200"), "{line}");
        loop {
            line.clear();
            r.read_line(&mut line).unwrap();
            if line.starts_with("event: progress") {
                break;
            }
        }
    }
    let mut times: Vec<Duration> = (0..21)
        .map(|_| {
            let t = std::time::Instant::now();
            let (status, v) = get(&s, &format!("/v1/jobs/{id}"));
            assert_eq!(status, 200, "{v}");
            let took = t.elapsed();
            std::thread::sleep(Duration::from_millis(50));
            took
        })
        .collect();
    times.sort();
    assert!(
        times[10] < Duration::from_millis(200),
        "median answer {:?} with 100 streams open (all: {times:?})",
        times[10]
    );
    let (status, _) = reply(agent().delete(&s.url(&format!("/v1/jobs/{id}"))).call());
    assert_eq!(status, 202);
    // Each stream then sees the job end.
    for r in &mut streams {
        let mut line = String::new();
        loop {
            line.clear();
            assert!(
                r.read_line(&mut line).unwrap() > 0,
                "the stream ended early"
            );
            if line.starts_with("event: end") {
                break;
            }
        }
    }
}

#[test]
fn a_cancelled_job_keeps_its_best_gains_marked_interrupted() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(&dir.path().join("q.db"), 1, None);
    let id = submit_long_job(&s);
    wait_for(&s, id, 60, |j| j["progress"]["rollouts"].as_i64() > Some(0));
    let cancel = || {
        reply(
            agent()
                .post(&s.url(&format!("/v1/jobs/{id}/cancel")))
                .send_empty(),
        )
    };
    let (status, _) = cancel();
    assert_eq!(status, 202);
    let job = wait_for(&s, id, 60, |j| j["state"] == "cancelled");
    assert_eq!(job["interrupted"], true);
    assert_eq!(job["progress"]["stopped"], "cancelled");
    let (status, file) = get(&s, &format!("/v1/jobs/{id}/gains"));
    assert_eq!(status, 200);
    assert_eq!(file["provenance"]["interrupted"], true);
    // A cancel that comes after the end leaves the job and its gains.
    let (status, v) = cancel();
    assert_eq!(status, 409, "{v}");
    assert!(v["errors"].to_string().contains("has ended"), "{v}");
    assert_eq!(get(&s, &format!("/v1/jobs/{id}/gains")).0, 200);
    // A DELETE of the ended job removes it.
    let (status, v) = reply(agent().delete(&s.url(&format!("/v1/jobs/{id}"))).call());
    assert_eq!((status, &v["removed"]), (200, &json!(true)), "{v}");
    let (status, _) = reply(agent().delete(&s.url(&format!("/v1/jobs/{id}"))).call());
    assert_eq!(status, 404);
}

#[test]
fn bad_requests_get_the_right_4xx_and_a_message() {
    let dir = tempfile::tempdir().unwrap();
    let token = dir.path().join("token");
    std::fs::write(&token, "s3cret\n").unwrap();
    let s = Server::start(&dir.path().join("q.db"), 1, Some(&token));
    let t = Some("s3cret");
    let said = |v: &Value, what: &str| {
        let errors = v["errors"].to_string();
        assert!(errors.contains(what), "{what:?} in {errors}");
    };
    let (status, v) = post(&s, "{\"scenario\": ", t);
    assert_eq!(status, 400);
    said(&v, "body: not JSON");
    let (status, v) = post(
        &s,
        r#"{"scenario": "paper", "axis": "roll", "budgt": 5}"#,
        t,
    );
    assert_eq!(status, 400);
    said(&v, "budgt: unknown field");
    let (status, v) = post(
        &s,
        r#"{"scenario": "paper", "axis": "rol", "max_ms": 0.5}"#,
        t,
    );
    assert_eq!(status, 400);
    said(&v, "axis: unknown axis");
    let (status, v) = post(
        &s,
        r#"{"scenario": {"schema": "quadtune.scenario/1", "name": "x"}, "axis": "roll"}"#,
        t,
    );
    assert_eq!(status, 400);
    said(&v, "scenario: missing field");
    let (status, v) = post(&s, r#"{"scenario": "flight", "budget": 5000000}"#, t);
    assert_eq!(status, 400);
    said(&v, "quadtune sweep");
    // The work is bounded, not only the search's count: many draws, or a
    // long case, with a small budget.
    let mut wide: Value = serde_json::from_str(
        &std::fs::read_to_string(repo().join("scenarios/flight.json")).unwrap(),
    )
    .unwrap();
    wide["monte_carlo"]["samples"] = json!(5000);
    let (status, v) = post(
        &s,
        &json!({"scenario": wide, "axis": "roll", "budget": 10}).to_string(),
        t,
    );
    assert_eq!(status, 400);
    said(&v, "5000 draws per candidate");
    let mut long: Value = serde_json::from_str(
        &std::fs::read_to_string(repo().join("scenarios/paper.json")).unwrap(),
    )
    .unwrap();
    long["cases"][0]["duration_s"] = json!(100000.0);
    let (status, v) = post(
        &s,
        &json!({"scenario": long, "axis": "roll", "budget": 10}).to_string(),
        t,
    );
    assert_eq!(status, 400, "{v}");
    said(
        &v,
        "integration steps (samples x 1 substeps) is more than one job may fly",
    );
    // Substeps count: a case of the paper's length at 100 substeps each.
    let mut fine = long.clone();
    fine["cases"][0]["duration_s"] = json!(10.0);
    fine["simulation"]["substeps"] = json!(100);
    let (status, v) = post(
        &s,
        &json!({"scenario": fine, "axis": "roll", "budget": 20000}).to_string(),
        t,
    );
    assert_eq!(status, 400, "{v}");
    said(&v, "(samples x 100 substeps) is more than one job may fly");
    // A name that would carry a parameter row into /export's file.
    let mut named = long.clone();
    named["cases"][0]["duration_s"] = json!(10.0);
    named["name"] = json!("x\n1\t1\tMC_ROLL_P\t9\t9");
    let (status, v) = post(
        &s,
        &json!({"scenario": named, "axis": "roll", "budget": 10}).to_string(),
        t,
    );
    assert_eq!(status, 400, "{v}");
    said(&v, "name: must not hold the control character");
    // A PI seed mapped onto the cascade (outer P = kp/kd) is refused.
    let mut pi = long.clone();
    pi["cases"][0]["duration_s"] = json!(10.0);
    pi["gains"]["roll"]["kd"] = json!(0.0);
    let (status, v) = post(
        &s,
        &json!({"scenario": pi, "axis": "roll", "structure": "cascade", "budget": 10}).to_string(),
        t,
    );
    assert_eq!(status, 400, "{v}");
    said(
        &v,
        "structure: the cascade is seeded with the scenario's gains.roll mapped",
    );
    let (status, v) = reply(
        agent()
            .post(&s.url("/v1/jobs"))
            .header("Authorization", "Bearer s3cret")
            .header("Content-Type", "text/plain")
            .send(r#"{"scenario": "paper", "axis": "roll", "budget": 20}"#),
    );
    assert_eq!(status, 415, "{v}");
    said(&v, "Content-Type: application/json");
    let body = r#"{"scenario": "paper", "axis": "roll", "budget": 20}"#;
    let (status, v) = post(&s, body, None);
    assert_eq!(status, 401);
    said(&v, "Authorization: Bearer");
    let (status, v) = post(&s, body, Some("guess"));
    assert_eq!(status, 401);
    said(&v, "wrong bearer token");
    // An oversized body: sent by hand, the status read while it is still
    // being written, since the server may answer and close before it ends
    // (which a client like ureq reports as a broken pipe, not a status).
    let tcp = std::net::TcpStream::connect(s.base.trim_start_matches("http://")).unwrap();
    tcp.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let mut writer = tcp.try_clone().unwrap();
    let sender = std::thread::spawn(move || {
        let body = format!(
            "{{\"scenario\": \"paper\", \"pad\": \"{}\"}}",
            "x".repeat(2 << 20)
        );
        let head = format!(
            "POST /v1/jobs HTTP/1.1\r\nHost: localhost\r\nAuthorization: Bearer s3cret\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n",
            body.len()
        );
        let _ = std::io::Write::write_all(&mut writer, head.as_bytes());
        let _ = std::io::Write::write_all(&mut writer, body.as_bytes());
    });
    let mut status_line = String::new();
    BufReader::new(tcp).read_line(&mut status_line).unwrap();
    assert!(status_line.starts_with("HTTP/1.1 413"), "{status_line}");
    sender.join().unwrap();
    // A page rebound to this address names its own host: refused before
    // any route (and before the token is asked for).
    for (host, origin) in [
        ("evil.example", ""),
        ("localhost", "Origin: http://evil.example\r\n"),
    ] {
        let mut tcp = std::net::TcpStream::connect(s.base.trim_start_matches("http://")).unwrap();
        tcp.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
        let head =
            format!("GET /v1/jobs HTTP/1.1\r\nHost: {host}\r\n{origin}Connection: close\r\n\r\n");
        std::io::Write::write_all(&mut tcp, head.as_bytes()).unwrap();
        let mut reply = String::new();
        std::io::Read::read_to_string(&mut tcp, &mut reply).unwrap();
        assert!(reply.starts_with("HTTP/1.1 421"), "{reply}");
        assert!(reply.contains("--allow-host"), "{reply}");
    }
    for path in ["/v1/jobs/12345", "/v1/jobs/abc", "/v1/jobs/7/gains"] {
        let (status, v) = get_as(&s, path, t);
        assert_eq!(status, 404, "{path}");
        said(&v, "no job");
    }
    // The one accepted job is the only job.
    let (status, v) = post(&s, body, t);
    assert_eq!(status, 201, "{v}");
    let (status, list) = get_as(&s, "/v1/jobs", t);
    assert_eq!(status, 200);
    assert_eq!(list["jobs"].as_array().unwrap().len(), 1);
}

#[test]
fn a_server_beyond_loopback_needs_a_token() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_quadtune"))
        .args(["serve", "--addr", "0.0.0.0:0", "--db"])
        .arg(dir.path().join("q.db"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("needs --token-file"), "{stderr}");

    // One store, one server: a second would queue the first's running jobs again.
    let first = Server::start(&dir.path().join("one.db"), 1, None);
    let second = Command::new(env!("CARGO_BIN_EXE_quadtune"))
        .args(["serve", "--addr", "127.0.0.1:0", "--db"])
        .arg(dir.path().join("one.db"))
        .output()
        .unwrap();
    assert_eq!(
        second.status.code(),
        Some(3),
        "the store is held: the machine's state, not bad input"
    );
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert!(
        stderr.contains("another quadtune serve uses this store"),
        "{stderr}"
    );
    drop(first);

    // With a token it starts, and then reads need it too (asked over loopback).
    let token = dir.path().join("token");
    std::fs::write(&token, "t0ken").unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_quadtune"))
        .args(["serve", "--addr", "0.0.0.0:0", "--db"])
        .arg(dir.path().join("q.db"))
        .arg("--token-file")
        .arg(&token)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stderr.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let port = line.trim().rsplit(':').next().unwrap().to_string();
    let s = Server {
        child,
        base: format!("http://127.0.0.1:{port}"),
    };
    let (status, v) = get(&s, "/v1/jobs");
    assert_eq!(status, 401, "{v}");
    let (status, _) = reply(
        agent()
            .get(&s.url("/v1/jobs"))
            .header("Authorization", "Bearer t0ken")
            .call(),
    );
    assert_eq!(status, 200);
}

/// A cascade job's gains reach the flight stacks as `quadtune export`
/// writes them; a one-loop job's are refused with the reason; its report
/// sets the tuned costs beside the paper's.
#[test]
fn a_finished_job_reports_and_exports_as_the_command_line_does() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(&dir.path().join("q.db"), 1, None);
    let cascade = r#"{"scenario": "paper", "axis": "roll", "budget": 200, "seed": 5, "structure": "cascade"}"#;
    let pid = r#"{"scenario": "paper", "axis": "roll", "budget": 20, "seed": 5}"#;
    let ids: Vec<i64> = [cascade, pid]
        .iter()
        .map(|b| post(&s, b, None).1["id"].as_i64().unwrap())
        .collect();
    for &id in &ids {
        wait_for(&s, id, 60, |j| j["state"] == "done");
    }
    let (status, report) = get(&s, &format!("/v1/jobs/{}/report", ids[0]));
    assert_eq!(status, 200);
    let roll = &report["axes"].as_array().unwrap()[0];
    assert_eq!(
        (roll["axis"].as_str(), roll["tuned"].as_bool()),
        (Some("roll"), Some(true))
    );
    let ratio = roll["cost"].as_f64().unwrap() / roll["paper_cost"].as_f64().unwrap();
    assert!((ratio - roll["ratio"].as_f64().unwrap()).abs() < 1e-12);

    let (_, file) = get(&s, &format!("/v1/jobs/{}/gains", ids[0]));
    let gains = dir.path().join("cascade.json");
    std::fs::write(&gains, serde_json::to_string_pretty(&file).unwrap()).unwrap();
    let params = |text: &str| -> Vec<String> {
        text.lines()
            .filter(|l| !l.starts_with('#'))
            .map(String::from)
            .collect()
    };
    for format in ["px4", "ardupilot"] {
        let (status, served) = get(&s, &format!("/v1/jobs/{}/export?format={format}", ids[0]));
        assert_eq!(status, 200);
        let cli = Command::new(env!("CARGO_BIN_EXE_quadtune"))
            .args([
                "export",
                gains.to_str().unwrap(),
                "--format",
                format,
                "--scenario",
            ])
            .arg(repo().join("scenarios/paper.json"))
            .output()
            .unwrap();
        assert!(
            cli.status.success(),
            "{}",
            String::from_utf8_lossy(&cli.stderr)
        );
        let cli = String::from_utf8(cli.stdout).unwrap();
        assert_eq!(params(served.as_str().unwrap()), params(&cli), "{format}");
        assert!(params(&cli).len() > 10);
    }
    let (status, v) = get(&s, &format!("/v1/jobs/{}/export?format=px4", ids[1]));
    assert_eq!(status, 409);
    assert!(v["errors"].to_string().contains("structure pid"), "{v}");
}

/// A server in `dir` with the token `t0ken` and `--allow-host host`, as
/// a proxy in front of it is set up.
fn behind_a_proxy(dir: &Path, host: &str) -> Server {
    let token = dir.join("token");
    std::fs::write(&token, "t0ken\n").unwrap();
    Server::start_with(
        &dir.join("q.db"),
        &[
            "--allow-host".into(),
            host.into(),
            "--token-file".into(),
            token.display().to_string(),
        ],
    )
}

/// Issue 41, finding 7: behind a proxy (`--allow-host`) a server bound to
/// loopback answered every read without its token. Once it has a token,
/// every route but the page needs it, whatever the `Host` and wherever it
/// is bound.
#[test]
fn with_a_token_every_route_but_the_page_needs_it_wherever_bound() {
    let dir = tempfile::tempdir().unwrap();
    let s = behind_a_proxy(dir.path(), "tuner.example.com");
    let t = Some("t0ken");
    let (status, job) = post(
        &s,
        r#"{"scenario": "paper", "axis": "roll", "budget": 20, "seed": 5}"#,
        t,
    );
    assert_eq!(status, 201, "{job}");
    let id = job["id"].as_i64().unwrap();
    wait_for_as(&s, id, 60, t, |j| j["state"] == "done");
    for host in ["tuner.example.com", "localhost", "127.0.0.1"] {
        for route in [
            "GET /v1/jobs",
            "GET /v1/jobs/1",
            "GET /v1/jobs/1/events",
            "GET /v1/jobs/1/gains",
            "GET /v1/jobs/1/report",
            "GET /v1/jobs/1/export?format=px4",
            "GET /v1/jobs/1/plots/roll-step.svg",
            "GET /v1/jobs/999",
            "POST /v1/jobs/1/cancel",
            "DELETE /v1/jobs/1",
        ] {
            let (status, body) = raw(&s, route, &[("Host", host)], "");
            assert_eq!(status, 401, "{route} with Host {host}: {body}");
            assert!(body.contains("Authorization: Bearer"), "{body}");
        }
        let (status, body) = raw(
            &s,
            "GET /v1/jobs",
            &[("Host", host), ("Authorization", "Bearer guess")],
            "",
        );
        assert_eq!(status, 401, "{body}");
        assert!(body.contains("wrong bearer token"), "{body}");
        // The page itself has nothing to hide: it asks for the token.
        let (status, page) = raw(&s, "GET /", &[("Host", host)], "");
        assert_eq!(status, 200, "{page}");
        assert!(page.contains(r#"<form id="submit""#));
    }
    let (status, list) = raw(
        &s,
        "GET /v1/jobs",
        &[
            ("Host", "tuner.example.com"),
            ("Authorization", "Bearer t0ken"),
        ],
        "",
    );
    assert_eq!(status, 200, "{list}");
    assert!(list.contains(r#""state":"done""#), "{list}");
}

/// Issue 41, finding 7: `--allow-host` says a proxy or a DNS name will
/// expose the server, so without a token it does not start, as beyond
/// loopback.
#[test]
fn a_server_named_for_a_proxy_needs_a_token() {
    let dir = tempfile::tempdir().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_quadtune"))
        .args([
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--allow-host",
            "tuner.example.com",
            "--db",
        ])
        .arg(dir.path().join("q.db"))
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // A server that starts says so on its first line and never ends it.
    let mut reader = BufReader::new(child.stderr.take().unwrap());
    let mut stderr = String::new();
    reader.read_line(&mut stderr).unwrap();
    if stderr.contains("listening on") {
        let _ = child.kill();
    } else {
        std::io::Read::read_to_string(&mut reader, &mut stderr).unwrap();
    }
    let status = child.wait().unwrap();
    assert!(!stderr.contains("listening on"), "started: {stderr}");
    assert_eq!(status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("--allow-host tuner.example.com") && stderr.contains("needs --token-file"),
        "{stderr}"
    );
    assert!(
        !dir.path().join("q.db").exists(),
        "refused before the store"
    );
}

/// Issue 41, finding 8, and docs/service.md's proxy section: a proxy on
/// https://tuner.example.com:8443 in front of 127.0.0.1:8000 forwards the
/// browser's `Host: tuner.example.com:8443` and `Origin:
/// https://tuner.example.com:8443`; the server is started as the doc says
/// (on an ephemeral port here) and takes them, and refuses every other
/// port or name with 421.
#[test]
fn the_documented_proxy_set_up_is_served_and_other_ports_get_421() {
    let doc = std::fs::read_to_string(repo().join("docs/service.md")).unwrap();
    for documented in [
        "quadtune serve --addr 127.0.0.1:8000 --allow-host tuner.example.com:8443 --token-file token",
        "listen 8443 ssl;",
        "server_name tuner.example.com;",
        "proxy_pass http://127.0.0.1:8000;",
        "proxy_set_header Host $http_host;",
    ] {
        assert!(doc.contains(documented), "docs/service.md: {documented:?}");
    }
    let dir = tempfile::tempdir().unwrap();
    let s = behind_a_proxy(dir.path(), "tuner.example.com:8443");
    let proxied = [
        ("Host", "tuner.example.com:8443"),
        ("Origin", "https://tuner.example.com:8443"),
        ("Authorization", "Bearer t0ken"),
    ];
    let (status, page) = raw(&s, "GET /", &proxied[..1], "");
    assert_eq!(status, 200, "{page}");
    let (status, v) = raw(
        &s,
        "POST /v1/jobs",
        &[&proxied[..], &[("Content-Type", "application/json")]].concat(),
        r#"{"scenario": "paper", "axis": "roll", "budget": 20, "seed": 5}"#,
    );
    assert_eq!(status, 201, "{v}");
    let (status, list) = raw(&s, "GET /v1/jobs", &proxied, "");
    assert_eq!(status, 200, "{list}");
    assert!(list.contains(r#""id":1"#), "{list}");
    // The name without a port is the default port (443 or 80), not the
    // proxy's; another port, scheme's default or name is another server.
    for (host, origin) in [
        ("tuner.example.com:8444", "https://tuner.example.com:8443"),
        ("tuner.example.com", "https://tuner.example.com:8443"),
        ("tuner.example.com:8443", "https://tuner.example.com:8444"),
        ("tuner.example.com:8443", "https://tuner.example.com"),
        ("tuner.example.com:8443", "https://evil.example:8443"),
        ("evil.example:8443", "https://tuner.example.com:8443"),
    ] {
        let headers = [
            ("Host", host),
            ("Origin", origin),
            ("Authorization", "Bearer t0ken"),
        ];
        let (status, body) = raw(&s, "GET /v1/jobs", &headers, "");
        assert_eq!(status, 421, "Host {host}, Origin {origin}: {body}");
        assert!(body.contains("--allow-host"), "{body}");
    }
    // The bound address and localhost at the bound port still are.
    let bound = s.base.trim_start_matches("http://").to_string();
    let port = bound.rsplit(':').next().unwrap().to_string();
    for host in [bound, format!("localhost:{port}")] {
        let (status, body) = raw(&s, "GET /", &[("Host", &host)], "");
        assert_eq!(status, 200, "{host}: {body}");
    }
}

/// `--allow-host` takes NAME or NAME:PORT; anything else is bad input
/// named in one line (exit 2), before the server starts.
#[test]
fn a_malformed_allow_host_is_refused_with_its_form() {
    let dir = tempfile::tempdir().unwrap();
    let token = dir.path().join("token");
    std::fs::write(&token, "t0ken\n").unwrap();
    for bad in [
        "tuner.example.com:",
        "tuner.example.com:0",
        "tuner.example.com:65536",
        "tuner.example.com:https",
        "https://tuner.example.com",
        "tuner.example.com/v1",
        ":8443",
        "tuner example.com",
        "",
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_quadtune"))
            .args(["serve", "--addr", "127.0.0.1:0", "--allow-host", bad])
            .arg("--token-file")
            .arg(&token)
            .arg("--db")
            .arg(dir.path().join("q.db"))
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{bad:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
        assert!(
            stderr.contains(&format!("--allow-host {bad:?}")) && stderr.contains("NAME:PORT"),
            "{bad:?}: {stderr}"
        );
    }
}
