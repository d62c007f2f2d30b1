//! The jobs, kept in SQLite (the bundled library: nothing to install):
//! every change is one statement or one transaction, so that a crash or a
//! `kill -9` leaves each row as it was before or after, never between. At
//! start, jobs that were running are queued again: a tuning is
//! deterministic, so running it again from the start gives the same gains.

use std::path::Path;
use std::sync::Mutex;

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
    /// The request as submitted.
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

/// What `DELETE` did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cancel {
    /// It was queued, and is now cancelled.
    Dequeued,
    /// It is running: its search is to stop and keep its best gains.
    Running,
    /// It had already ended.
    Ended,
    /// No such job.
    Missing,
}

/// The job store, and the lock that keeps a second server off it.
pub struct Db(Mutex<Connection>, #[allow(dead_code)] std::fs::File);

/// Starts of one job before a server start fails it instead.
pub const MAX_ATTEMPTS: u32 = 3;

const NOW: &str = "strftime('%Y-%m-%dT%H:%M:%fZ', 'now')";

const COLUMNS: &str = "id, state, request, rollouts, budget, best, created_at, started_at, finished_at, error, interrupted, gains IS NOT NULL";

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
                attempts INTEGER NOT NULL DEFAULT 0
            );",
        )?;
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
                "UPDATE jobs SET state = 'cancelled', finished_at = {NOW}
                 WHERE state = 'running' AND cancel = 1"
            ),
            [],
        )?;
        conn.execute(
            "UPDATE jobs SET state = 'queued', rollouts = 0, best = '{}', started_at = NULL WHERE state = 'running'",
            [],
        )?;
        Ok(Db(Mutex::new(conn), lock))
    }

    fn conn(&self) -> std::sync::MutexGuard<'_, Connection> {
        self.0.lock().unwrap_or_else(|e| e.into_inner())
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
        Ok(Some(id))
    }

    /// Takes the oldest queued job: (id, request).
    pub fn claim(&self) -> rusqlite::Result<Option<(i64, String)>> {
        self.conn()
            .query_row(
                &format!(
                    "UPDATE jobs SET state = 'running', started_at = {NOW}, attempts = attempts + 1
                     WHERE id = (SELECT id FROM jobs WHERE state = 'queued' ORDER BY id LIMIT 1)
                     RETURNING id, request"
                ),
                [],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .optional()
    }

    /// Records a running job's progress.
    pub fn progress(
        &self,
        id: i64,
        rollouts: usize,
        best: &serde_json::Value,
    ) -> rusqlite::Result<()> {
        self.conn().execute(
            "UPDATE jobs SET rollouts = ?2, best = ?3 WHERE id = ?1 AND state = 'running'",
            params![id, rollouts as i64, best.to_string()],
        )?;
        Ok(())
    }

    /// Ends a running job: `done` (or `cancelled`, when it was asked to
    /// stop) with its gain file, or `failed` with the reason.
    pub fn finish(&self, id: i64, outcome: Result<(String, bool), String>) -> rusqlite::Result<()> {
        let conn = self.conn();
        match outcome {
            Ok((gains, interrupted)) => conn.execute(
                &format!(
                    "UPDATE jobs SET state = CASE WHEN cancel = 1 THEN 'cancelled' ELSE 'done' END,
                     gains = ?2, interrupted = ?3, finished_at = {NOW} WHERE id = ?1 AND state = 'running'"
                ),
                params![id, gains, interrupted],
            )?,
            Err(e) => conn.execute(
                &format!("UPDATE jobs SET state = 'failed', error = ?2, finished_at = {NOW} WHERE id = ?1 AND state = 'running'"),
                params![id, e],
            )?,
        };
        Ok(())
    }

    /// Cancels job `id`.
    pub fn cancel(&self, id: i64) -> rusqlite::Result<Cancel> {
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
                        "UPDATE jobs SET state = 'cancelled', finished_at = {NOW} WHERE id = ?1"
                    ),
                    [id],
                )?;
                Cancel::Dequeued
            }
            Some("running") => {
                tx.execute("UPDATE jobs SET cancel = 1 WHERE id = ?1", [id])?;
                Cancel::Running
            }
            Some(_) => Cancel::Ended,
        };
        tx.commit()?;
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

    /// Every job, newest first.
    pub fn list(&self) -> rusqlite::Result<Vec<JobRow>> {
        let conn = self.conn();
        let mut stmt = conn.prepare(&format!("SELECT {COLUMNS} FROM jobs ORDER BY id DESC"))?;
        stmt.query_map([], row)?.collect()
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
    })
}

#[cfg(test)]
mod tests {
    use super::*;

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
            db.finish(1, Ok(("{}".into(), false))).unwrap();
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
        assert_eq!(db.list().unwrap().len(), 3);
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
            assert_eq!(db.cancel(1).unwrap(), Cancel::Running);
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
        assert_eq!(db.cancel(2).unwrap(), Cancel::Dequeued);
        assert_eq!(db.get(2).unwrap().unwrap().state, "cancelled");
        assert_eq!(db.cancel(1).unwrap(), Cancel::Running);
        assert!(db.cancelling(1).unwrap());
        db.finish(1, Ok(("{}".into(), true))).unwrap();
        let one = db.get(1).unwrap().unwrap();
        assert_eq!((one.state.as_str(), one.interrupted), ("cancelled", true));
        assert_eq!(db.cancel(1).unwrap(), Cancel::Ended);
        assert_eq!(db.cancel(99).unwrap(), Cancel::Missing);
        db.finish(3, Err("not running".into())).unwrap();
        assert_eq!(
            db.get(3).unwrap().unwrap().state,
            "queued",
            "only a running job ends"
        );
    }
}
