//! The jobs, kept in SQLite (the bundled library: nothing to install):
//! every change is one statement or one transaction, so that a crash or a
//! `kill -9` leaves each row as it was before or after, never between. At
//! start, jobs that were running are queued again: a tuning is
//! deterministic, so running it again from the start gives the same gains.

use std::path::Path;
use std::sync::{Arc, Mutex};

use rusqlite::{Connection, OptionalExtension, params};
use serde::Serialize;

/// A job's state.
pub const STATES: [&str; 5] = ["queued", "running", "done", "failed", "cancelled"];

/// A job as stored.
#[derive(Debug, Clone, Serialize)]
pub struct JobRow {
    /// Its number.
    pub id: i64,
    /// queued, running, done, failed or cancelled.
    pub state: String,
    /// The request as submitted (in a listing, what it asks: [`asks`]).
    pub request: serde_json::Value,
    /// Rollouts flown so far.
    pub rollouts: i64,
    /// The run's budget.
    pub budget: i64,
    /// Best objective so far, per axis.
    pub best: serde_json::Value,
    /// When it was submitted, started and finished (UTC, RFC 3339).
    pub created_at: String,
    /// When it last started.
    pub started_at: Option<String>,
    /// When it ended.
    pub finished_at: Option<String>,
    /// Why it failed.
    pub error: Option<String>,
    /// Its gains are the best so far of a stopped search.
    pub interrupted: bool,
    /// Why its search ended, once it has: `converged`, `budget` or
    /// `cancelled` ([`quadtune_tune::tuning::Ended`]); a job cancelled
    /// while queued ended `cancelled` without a search.
    pub stopped: Option<String>,
    /// Whether it has a gain file.
    pub has_gains: bool,
}

/// Why the store cannot be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// SQLite refused it.
    #[error("{0}")]
    Sqlite(#[from] rusqlite::Error),
    /// Its lock file cannot be had.
    #[error("{0}")]
    Lock(String),
}

/// A job that ended with a gain file.
#[derive(Debug, Clone, PartialEq)]
pub struct Finished {
    /// The gain file.
    pub gains: String,
    /// Its search was stopped before its end, on request.
    pub interrupted: bool,
    /// Why the search ended ([`JobRow::stopped`]).
    pub stopped: &'static str,
}

/// What a cancel did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cancel {
    /// It was queued, and is now cancelled.
    Dequeued,
    /// It is running: its search is to stop and keep its best gains.
    Running,
    /// It had ended, and is now removed.
    Removed,
    /// It had ended, and is kept as it was ([`IfEnded::Keep`]).
    Ended,
    /// No such job.
    Missing,
}

/// What a cancel does to a job that has already ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IfEnded {
    /// Removes it (`DELETE`).
    Remove,
    /// Leaves it (`POST .../cancel`: a cancel that reaches a job just
    /// after it ended must not delete its gains).
    Keep,
}

/// The job store, the lock that keeps a second server off it, and the
/// channel every change of a job is sent on (its row after the change):
/// event streams listen there instead of reading the store each.
pub struct Db {
    conn: Mutex<Connection>,
    _lock: std::fs::File,
    changes: tokio::sync::broadcast::Sender<Arc<JobRow>>,
}

/// Changes a slow listener may fall behind by before it reads the store.
const CHANGES_KEPT: usize = 256;

/// What a listing shows of a request instead of its body (which may be a
/// scenario of up to 1 MiB): the suite (`inline` for a scenario object),
/// the axis, method, budget, seed and structure. [`asks`] says the same of
/// a body.
const ASKS: &str = "json_object(
    'scenario', CASE WHEN json_type(request, '$.scenario') = 'text'
                THEN json_extract(request, '$.scenario') ELSE 'inline' END,
    'axis', json_extract(request, '$.axis'),
    'method', json_extract(request, '$.method'),
    'budget', json_extract(request, '$.budget'),
    'seed', json_extract(request, '$.seed'),
    'structure', json_extract(request, '$.structure'))";

/// What a listing shows of `request` ([`ASKS`], computed here).
pub fn asks(request: &serde_json::Value) -> serde_json::Value {
    let field = |k: &str| request.get(k).cloned().unwrap_or(serde_json::Value::Null);
    let scenario = match request.get("scenario") {
        Some(serde_json::Value::String(s)) => serde_json::Value::String(s.clone()),
        _ => "inline".into(),
    };
    serde_json::json!({
        "scenario": scenario,
        "axis": field("axis"),
        "method": field("method"),
        "budget": field("budget"),
        "seed": field("seed"),
        "structure": field("structure"),
    })
}

/// Most jobs one page of a listing holds.
pub const MAX_PAGE: usize = 200;

/// Starts of one job before a server start fails it instead.
pub const MAX_ATTEMPTS: u32 = 3;

const NOW: &str = "strftime('%Y-%m-%dT%H:%M:%fZ', 'now')";

const COLUMNS: &str = "id, state, request, rollouts, budget, best, created_at, started_at, finished_at, error, interrupted, gains IS NOT NULL, stopped";

impl Db {
    /// Opens (creating) the store at `path` and queues again the jobs that
    /// were running when the last server stopped.
    pub fn open(path: &Path) -> Result<Db, OpenError> {
        let lock_path = path.with_extension("lock");
        // Not truncated: the lock's holder may have written into it.
        let lock = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&lock_path)
            .map_err(|e| OpenError::Lock(e.to_string()))?;
        // Two servers on one store would each queue the other's running jobs again.
        lock.try_lock().map_err(|_| {
            OpenError::Lock(format!(
                "{} is held: another quadtune serve uses this store",
                lock_path.display()
            ))
        })?;
        let conn = Connection::open(path)?;
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "FULL")?;
        conn.busy_timeout(std::time::Duration::from_secs(5))?;
        conn.execute_batch(
            "CREATE TABLE IF NOT EXISTS jobs (
                id INTEGER PRIMARY KEY AUTOINCREMENT,
                state TEXT NOT NULL CHECK (state IN ('queued', 'running', 'done', 'failed', 'cancelled')),
                request TEXT NOT NULL,
                budget INTEGER NOT NULL,
                rollouts INTEGER NOT NULL DEFAULT 0,
                best TEXT NOT NULL DEFAULT '{}',
                created_at TEXT NOT NULL,
                started_at TEXT,
                finished_at TEXT,
                gains TEXT,
                error TEXT,
                interrupted INTEGER NOT NULL DEFAULT 0,
                cancel INTEGER NOT NULL DEFAULT 0,
                attempts INTEGER NOT NULL DEFAULT 0,
                stopped TEXT
            );",
        )?;
        // A store written before `stopped` existed gains the column; its
        // jobs' reasons stay unknown (NULL).
        let has_stopped: bool = conn.query_row(
            "SELECT COUNT(*) > 0 FROM pragma_table_info('jobs') WHERE name = 'stopped'",
            [],
            |r| r.get(0),
        )?;
        if !has_stopped {
            conn.execute_batch("ALTER TABLE jobs ADD COLUMN stopped TEXT")?;
        }
        // A job that was running each of the last times a server stopped
        // may be what stops it: it fails rather than stop the next one.
        conn.execute(
            &format!(
                "UPDATE jobs SET state = 'failed', finished_at = {NOW},
                 error = 'the server stopped while running this job ' || attempts || ' times'
                 WHERE state = 'running' AND attempts >= {MAX_ATTEMPTS}"
            ),
            [],
        )?;
        // A job asked to stop before the last server did is not run again.
        conn.execute(
            &format!(
                "UPDATE jobs SET state = 'cancelled', stopped = 'cancelled', finished_at = {NOW}
                 WHERE state = 'running' AND cancel = 1"
            ),
            [],
        )?;
        conn.execute(
            "UPDATE jobs SET state = 'queued', rollouts = 0, best = '{}', started_at = NULL WHERE state = 'running'",
            [],
        )?;
        Ok(Db {
            conn: Mutex::new(conn),
            _lock: lock,
            changes: tokio::sync::broadcast::channel(CHANGES_KEPT).0,
        })
    }

    fn conn(&self) -> std::sync::MutexGuard<'_, Connection> {
        self.conn.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Every change of a job from now on: its row after the change.
    pub fn changes(&self) -> tokio::sync::broadcast::Receiver<Arc<JobRow>> {
        self.changes.subscribe()
    }

    /// Sends job `id`'s row after a change (nothing when no one listens).
    fn changed(&self, id: i64) -> rusqlite::Result<()> {
        if self.changes.receiver_count() > 0
            && let Some(row) = self.get(id)?
        {
            let _ = self.changes.send(Arc::new(row));
        }
        Ok(())
    }

    /// Removes the jobs that ended more than `days` days ago; returns how
    /// many.
    pub fn prune(&self, days: u32) -> rusqlite::Result<usize> {
        self.conn().execute(
            &format!(
                "DELETE FROM jobs WHERE state IN ('done', 'failed', 'cancelled')
                 AND finished_at < strftime('%Y-%m-%dT%H:%M:%fZ', 'now', '-{days} days')"
            ),
            [],
        )
    }

    /// Queues a job, unless `max_queued` are queued already (then None).
    pub fn submit(
        &self,
        request: &serde_json::Value,
        budget: usize,
        max_queued: usize,
    ) -> rusqlite::Result<Option<i64>> {
        let mut conn = self.conn();
        let tx = conn.transaction()?;
        let queued: i64 = tx.query_row(
            "SELECT COUNT(*) FROM jobs WHERE state = 'queued'",
            [],
            |r| r.get(0),
        )?;
        if queued as usize >= max_queued {
            return Ok(None);
        }
        tx.execute(
            &format!("INSERT INTO jobs (state, request, budget, created_at) VALUES ('queued', ?1, ?2, {NOW})"),
            params![request.to_string(), budget as i64],
        )?;
        let id = tx.last_insert_rowid();
        tx.commit()?;
        drop(conn);
        self.changed(id)?;
        Ok(Some(id))
    }

    /// Takes the oldest queued job: (id, request).
    pub fn claim(&self) -> rusqlite::Result<Option<(i64, String)>> {
        let claimed: Option<(i64, String)> = self
            .conn()
            .query_row(
                &format!(
                    "UPDATE jobs SET state = 'running', started_at = {NOW}, attempts = attempts + 1
                     WHERE id = (SELECT id FROM jobs WHERE state = 'queued' ORDER BY id LIMIT 1)
                     RETURNING id, request"
                ),
                [],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .optional()?;
        if let Some((id, _)) = &claimed {
            self.changed(*id)?;
        }
        Ok(claimed)
    }

    /// Records a running job's progress.
    pub fn progress(
        &self,
        id: i64,
        rollouts: usize,
        best: &serde_json::Value,
    ) -> rusqlite::Result<()> {
        let n = self.conn().execute(
            "UPDATE jobs SET rollouts = ?2, best = ?3 WHERE id = ?1 AND state = 'running'",
            params![id, rollouts as i64, best.to_string()],
        )?;
        if n > 0 {
            self.changed(id)?;
        }
        Ok(())
    }

    /// Ends a running job: `done` (or `cancelled`, when it was asked to
    /// stop and its search stopped for it; a search that ended on its own
    /// first is done) with its gain file, or `failed` with the reason.
    pub fn finish(&self, id: i64, outcome: Result<Finished, String>) -> rusqlite::Result<()> {
        let conn = self.conn();
        match outcome {
            Ok(f) => conn.execute(
                &format!(
                    "UPDATE jobs SET state = CASE WHEN cancel = 1 AND ?3 THEN 'cancelled' ELSE 'done' END,
                     gains = ?2, interrupted = ?3, stopped = ?4, finished_at = {NOW}
                     WHERE id = ?1 AND state = 'running'"
                ),
                params![id, f.gains, f.interrupted, f.stopped],
            )?,
            Err(e) => conn.execute(
                &format!("UPDATE jobs SET state = 'failed', error = ?2, finished_at = {NOW} WHERE id = ?1 AND state = 'running'"),
                params![id, e],
            )?,
        };
        drop(conn);
        self.changed(id)
    }

    /// Cancels job `id` (queued or running); an ended one is removed or
    /// kept as `ended` says.
    pub fn cancel(&self, id: i64, ended: IfEnded) -> rusqlite::Result<Cancel> {
        let mut conn = self.conn();
        let tx = conn.transaction()?;
        let state: Option<String> = tx
            .query_row("SELECT state FROM jobs WHERE id = ?1", [id], |r| r.get(0))
            .optional()?;
        let result = match state.as_deref() {
            None => Cancel::Missing,
            Some("queued") => {
                tx.execute(
                    &format!(
                        "UPDATE jobs SET state = 'cancelled', stopped = 'cancelled', finished_at = {NOW} WHERE id = ?1"
                    ),
                    [id],
                )?;
                Cancel::Dequeued
            }
            Some("running") => {
                tx.execute("UPDATE jobs SET cancel = 1 WHERE id = ?1", [id])?;
                Cancel::Running
            }
            Some(_) if ended == IfEnded::Keep => Cancel::Ended,
            Some(_) => {
                tx.execute("DELETE FROM jobs WHERE id = ?1", [id])?;
                Cancel::Removed
            }
        };
        tx.commit()?;
        drop(conn);
        if result == Cancel::Dequeued {
            self.changed(id)?;
        }
        Ok(result)
    }

    /// Whether running job `id` was asked to stop.
    pub fn cancelling(&self, id: i64) -> rusqlite::Result<bool> {
        self.conn()
            .query_row("SELECT cancel FROM jobs WHERE id = ?1", [id], |r| r.get(0))
    }

    /// Job `id`.
    pub fn get(&self, id: i64) -> rusqlite::Result<Option<JobRow>> {
        self.conn()
            .query_row(
                &format!("SELECT {COLUMNS} FROM jobs WHERE id = ?1"),
                [id],
                row,
            )
            .optional()
    }

    /// Up to `limit` jobs (at most [`MAX_PAGE`]) numbered below `before`,
    /// newest first, each with what it asks ([`ASKS`]) for its request.
    pub fn list(&self, before: Option<i64>, limit: usize) -> rusqlite::Result<Vec<JobRow>> {
        let columns = COLUMNS.replacen("request", ASKS, 1);
        let conn = self.conn();
        let mut stmt = conn.prepare(&format!(
            "SELECT {columns} FROM jobs WHERE id < ?1 ORDER BY id DESC LIMIT ?2"
        ))?;
        let before = before.unwrap_or(i64::MAX);
        let limit = limit.min(MAX_PAGE) as i64;
        stmt.query_map(params![before, limit], row)?.collect()
    }

    /// Job `id`'s gain file.
    pub fn gains(&self, id: i64) -> rusqlite::Result<Option<String>> {
        Ok(self
            .conn()
            .query_row("SELECT gains FROM jobs WHERE id = ?1", [id], |r| r.get(0))
            .optional()?
            .flatten())
    }
}

fn row(r: &rusqlite::Row<'_>) -> rusqlite::Result<JobRow> {
    let json = |s: String| serde_json::from_str(&s).unwrap_or(serde_json::Value::Null);
    Ok(JobRow {
        id: r.get(0)?,
        state: r.get(1)?,
        request: json(r.get(2)?),
        rollouts: r.get(3)?,
        budget: r.get(4)?,
        best: json(r.get(5)?),
        created_at: r.get(6)?,
        started_at: r.get(7)?,
        finished_at: r.get(8)?,
        error: r.get(9)?,
        interrupted: r.get(10)?,
        has_gains: r.get(11)?,
        stopped: r.get(12)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn finished(interrupted: bool) -> Finished {
        Finished {
            gains: "{}".into(),
            interrupted,
            stopped: if interrupted {
                "cancelled"
            } else {
                "converged"
            },
        }
    }

    #[test]
    fn jobs_survive_a_reopen_and_running_ones_are_queued_again() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("jobs.db");
        let request = serde_json::json!({"scenario": "paper"});
        {
            let db = Db::open(&path).unwrap();
            assert_eq!(db.submit(&request, 100, 10).unwrap(), Some(1));
            assert_eq!(db.submit(&request, 100, 10).unwrap(), Some(2));
            assert_eq!(db.submit(&request, 100, 10).unwrap(), Some(3));
            assert_eq!(db.claim().unwrap().map(|c| c.0), Some(1));
            db.finish(1, Ok(finished(false))).unwrap();
            assert_eq!(db.claim().unwrap().map(|c| c.0), Some(2));
            db.progress(2, 40, &serde_json::json!({"roll": 1.5}))
                .unwrap();
            // Dropped mid-job, as a killed server.
        }
        let db = Db::open(&path).unwrap();
        let state = |id| db.get(id).unwrap().unwrap();
        assert_eq!(state(1).state, "done");
        assert!(state(1).has_gains);
        assert_eq!((state(2).state.as_str(), state(2).rollouts), ("queued", 0));
        assert_eq!(state(3).state, "queued");
        assert_eq!(db.claim().unwrap().map(|c| c.0), Some(2), "oldest first");
        assert_eq!(db.list(None, 10).unwrap().len(), 3);
    }

    /// A job cancelled while it ran, then the server stopped before it
    /// ended, is cancelled at the next start, not queued with its flag set.
    /// The lock file's contents survive an open.
    #[test]
    fn a_job_cancelled_while_running_is_not_run_again() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("jobs.db");
        let request = serde_json::json!({"scenario": "paper"});
        std::fs::write(dir.path().join("jobs.lock"), "pid 1\n").unwrap();
        {
            let db = Db::open(&path).unwrap();
            db.submit(&request, 100, 10).unwrap();
            db.submit(&request, 100, 10).unwrap();
            assert_eq!(db.claim().unwrap().map(|c| c.0), Some(1));
            assert_eq!(db.cancel(1, IfEnded::Remove).unwrap(), Cancel::Running);
        }
        assert_eq!(
            std::fs::read_to_string(dir.path().join("jobs.lock")).unwrap(),
            "pid 1\n"
        );
        let db = Db::open(&path).unwrap();
        assert_eq!(db.get(1).unwrap().unwrap().state, "cancelled");
        assert_eq!(db.claim().unwrap().map(|c| c.0), Some(2));
    }

    #[test]
    fn a_job_that_was_running_at_each_of_three_stops_fails() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("jobs.db");
        let request = serde_json::json!({"scenario": "paper"});
        Db::open(&path).unwrap().submit(&request, 1, 10).unwrap();
        for attempt in 1..=MAX_ATTEMPTS {
            let db = Db::open(&path).unwrap();
            assert_eq!(
                db.get(1).unwrap().unwrap().state,
                "queued",
                "start {attempt}"
            );
            assert_eq!(db.claim().unwrap().map(|c| c.0), Some(1));
            assert!(Db::open(&path).is_err(), "a second server on the store");
        }
        let db = Db::open(&path).unwrap();
        let job = db.get(1).unwrap().unwrap();
        assert_eq!(job.state, "failed");
        assert_eq!(
            job.error.as_deref(),
            Some("the server stopped while running this job 3 times")
        );
    }

    #[test]
    fn the_queue_is_bounded_and_a_cancel_depends_on_the_state() {
        let dir = tempfile::tempdir().unwrap();
        let db = Db::open(&dir.path().join("jobs.db")).unwrap();
        let request = serde_json::json!({"scenario": "paper"});
        assert!(db.submit(&request, 1, 2).unwrap().is_some());
        assert!(db.submit(&request, 1, 2).unwrap().is_some());
        assert_eq!(
            db.submit(&request, 1, 2).unwrap(),
            None,
            "two queued is full"
        );
        assert_eq!(db.claim().unwrap().map(|c| c.0), Some(1));
        assert!(
            db.submit(&request, 1, 2).unwrap().is_some(),
            "a claim frees a place"
        );
        assert_eq!(db.cancel(2, IfEnded::Remove).unwrap(), Cancel::Dequeued);
        let two = db.get(2).unwrap().unwrap();
        assert_eq!(
            (two.state.as_str(), two.stopped.as_deref()),
            ("cancelled", Some("cancelled"))
        );
        assert_eq!(db.cancel(1, IfEnded::Remove).unwrap(), Cancel::Running);
        assert!(db.cancelling(1).unwrap());
        db.finish(1, Ok(finished(true))).unwrap();
        let one = db.get(1).unwrap().unwrap();
        assert_eq!(
            (one.state.as_str(), one.interrupted, one.stopped.as_deref()),
            ("cancelled", true, Some("cancelled"))
        );
        assert_eq!(db.cancel(1, IfEnded::Keep).unwrap(), Cancel::Ended);
        assert_eq!(
            db.get(1).unwrap().unwrap().state,
            "cancelled",
            "a cancel-only request leaves an ended job as it was"
        );
        assert_eq!(db.cancel(1, IfEnded::Remove).unwrap(), Cancel::Removed);
        assert!(
            db.get(1).unwrap().is_none(),
            "an ended job's DELETE removes it"
        );
        assert_eq!(db.cancel(99, IfEnded::Remove).unwrap(), Cancel::Missing);
        db.finish(3, Err("not running".into())).unwrap();
        assert_eq!(
            db.get(3).unwrap().unwrap().state,
            "queued",
            "only a running job ends"
        );
        // A cancel that reaches a search after it ended on its own: done.
        assert_eq!(db.claim().unwrap().map(|c| c.0), Some(3));
        assert_eq!(db.cancel(3, IfEnded::Keep).unwrap(), Cancel::Running);
        db.finish(3, Ok(finished(false))).unwrap();
        let three = db.get(3).unwrap().unwrap();
        assert_eq!(
            (three.state.as_str(), three.stopped.as_deref()),
            ("done", Some("converged"))
        );
    }

    /// A listing pages newest first and shows what a request asks, the same
    /// in SQL as in Rust ([`asks`]), never its body; every change reaches a
    /// listener; retention removes only ended jobs past it.
    #[test]
    fn a_listing_pages_and_summarises_and_changes_are_sent_and_old_jobs_pruned() {
        let dir = tempfile::tempdir().unwrap();
        let db = Db::open(&dir.path().join("jobs.db")).unwrap();
        let mut changes = db.changes();
        let inline = serde_json::json!({"scenario": {"schema": "quadtune.scenario/1", "name": "big"},
            "axis": "roll", "method": "nm", "budget": 40, "seed": 3});
        let named = serde_json::json!({"scenario": "flight", "axis": "all"});
        for i in 0..5 {
            let r = if i % 2 == 0 { &inline } else { &named };
            db.submit(r, 40, 100).unwrap();
        }
        let page = db.list(None, 2).unwrap();
        assert_eq!(page.iter().map(|j| j.id).collect::<Vec<_>>(), [5, 4]);
        let rest = db.list(Some(4), 10).unwrap();
        assert_eq!(rest.iter().map(|j| j.id).collect::<Vec<_>>(), [3, 2, 1]);
        for j in page.iter().chain(&rest) {
            let full = db.get(j.id).unwrap().unwrap();
            assert_eq!(j.request, asks(&full.request), "job {}", j.id);
        }
        assert_eq!(rest[0].request["scenario"], "inline");
        assert_eq!(
            rest[1].request,
            serde_json::json!({"scenario": "flight", "axis": "all",
            "method": null, "budget": null, "seed": null, "structure": null})
        );
        assert_eq!(
            db.list(None, 10_000).unwrap().len(),
            5,
            "capped at MAX_PAGE, not refused"
        );
        // Five submissions, then a claim and a progress: each sent with its row.
        db.claim().unwrap();
        db.progress(1, 7, &serde_json::json!({"roll": 1.0}))
            .unwrap();
        let sent: Vec<(i64, String, i64)> = (0..7)
            .map(|_| {
                let r = changes.try_recv().unwrap();
                (r.id, r.state.clone(), r.rollouts)
            })
            .collect();
        assert_eq!(sent[5], (1, "running".into(), 0));
        assert_eq!(sent[6], (1, "running".into(), 7));
        assert!(changes.try_recv().is_err(), "nothing more");
        // Retention: job 1 ended long ago, job 2 just now; 3-5 are queued.
        db.finish(1, Ok(finished(false))).unwrap();
        db.cancel(2, IfEnded::Remove).unwrap();
        db.conn()
            .execute(
                "UPDATE jobs SET finished_at = '2020-01-01T00:00:00.000Z' WHERE id = 1",
                [],
            )
            .unwrap();
        assert_eq!(db.prune(30).unwrap(), 1);
        assert!(db.get(1).unwrap().is_none());
        assert_eq!(db.get(2).unwrap().unwrap().state, "cancelled");
        assert_eq!(db.list(None, 10).unwrap().len(), 4);
    }

    /// A store written before jobs recorded why they ended opens, gains the
    /// column, keeps its jobs (their reason unknown) and records it anew.
    #[test]
    fn a_store_without_the_stopped_column_gains_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("jobs.db");
        // Today's store less the column: the schema jobs had before it.
        drop(Db::open(&path).unwrap());
        {
            let old = Connection::open(&path).unwrap();
            old.execute_batch(
                "ALTER TABLE jobs DROP COLUMN stopped;
                INSERT INTO jobs (state, request, budget, created_at, gains)
                VALUES ('done', '{\"scenario\": \"paper\"}', 10, '2026-01-01T00:00:00Z', '{}');",
            )
            .unwrap();
            let columns: i64 = old
                .query_row(
                    "SELECT COUNT(*) FROM pragma_table_info('jobs') WHERE name = 'stopped'",
                    [],
                    |r| r.get(0),
                )
                .unwrap();
            assert_eq!(columns, 0);
        }
        let db = Db::open(&path).unwrap();
        let one = db.get(1).unwrap().unwrap();
        assert_eq!((one.state.as_str(), one.stopped), ("done", None));
        let request = serde_json::json!({"scenario": "paper"});
        assert_eq!(db.submit(&request, 10, 10).unwrap(), Some(2));
        db.claim().unwrap();
        db.finish(
            2,
            Ok(Finished {
                gains: "{}".into(),
                interrupted: false,
                stopped: "budget",
            }),
        )
        .unwrap();
        assert_eq!(
            db.get(2).unwrap().unwrap().stopped.as_deref(),
            Some("budget")
        );
        drop(db);
        // Opened again, the column is not added twice.
        assert!(Db::open(&path).is_ok());
    }
}
