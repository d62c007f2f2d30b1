//! The workers: each takes the oldest queued job, tunes it on the rayon
//! pool as `optimize` would, records its progress every quarter second and
//! its gain file at the end. A cancel is read every quarter second and
//! reaches the rollouts flying then, which end at their next check (every
//! 25 samples): the search keeps the best gains so far, marked
//! interrupted, as Ctrl-C does for `optimize`.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use quadtune_sim::Axis;
use quadtune_tune::search::Progress;
use quadtune_tune::tuning;

use crate::db::{Db, Finished};
use crate::job::JobRequest;

/// How often a running job's progress is written, and its cancel flag read.
const TICK: Duration = Duration::from_millis(250);

/// Starts `n` workers on `db`; they run until `stop` is set.
pub fn start(db: Arc<Db>, n: usize, stop: Arc<AtomicBool>) -> Vec<std::thread::JoinHandle<()>> {
    (0..n)
        .map(|i| {
            let (db, stop) = (db.clone(), stop.clone());
            std::thread::Builder::new()
                .name(format!("quadtune-worker-{i}"))
                .spawn(move || work(&db, &stop))
                .expect("a worker thread starts")
        })
        .collect()
}

fn work(db: &Arc<Db>, stop: &AtomicBool) {
    while !stop.load(Ordering::Relaxed) {
        match db.claim() {
            Ok(Some((id, request))) => run(db, id, &request),
            Ok(None) => std::thread::sleep(Duration::from_millis(100)),
            Err(e) => {
                eprintln!("quadtune: worker: the job store: {e}");
                std::thread::sleep(Duration::from_secs(1));
            }
        }
    }
}

/// A job's progress: rollouts and best objective per axis.
struct Live {
    db_id: i64,
    state: Mutex<BTreeMap<Axis, (usize, f64)>>,
}

impl Live {
    fn record(&self, db: &Db) {
        let st = self.state.lock().unwrap_or_else(|e| e.into_inner());
        let rollouts = st.values().map(|v| v.0).sum();
        let best: serde_json::Map<String, serde_json::Value> = st
            .iter()
            .filter(|(_, v)| v.1.is_finite())
            .map(|(a, v)| (a.name().to_string(), serde_json::json!(v.1)))
            .collect();
        if let Err(e) = db.progress(self.db_id, rollouts, &serde_json::Value::Object(best)) {
            eprintln!("quadtune: job {}: progress: {e}", self.db_id);
        }
    }
}

impl Progress for Live {
    fn update(&self, axis: Axis, rollouts: usize, best: f64) {
        let mut st = self.state.lock().unwrap_or_else(|e| e.into_inner());
        st.insert(axis, (rollouts, best));
    }
}

fn run(db: &Arc<Db>, id: i64, request: &str) {
    let outcome = JobRequest::parse(request.as_bytes())
        .map_err(|e| format!("the stored request: {}", e.join("; ")))
        .and_then(|r| r.tuning().map_err(|e| e.join("; ")));
    let request = match outcome {
        Ok(r) => r,
        Err(e) => {
            let _ = db.finish(id, Err(e));
            return;
        }
    };
    let live = Arc::new(Live {
        db_id: id,
        state: Mutex::new(BTreeMap::new()),
    });
    let stop = Arc::new(AtomicBool::new(false));
    let done = Arc::new(AtomicBool::new(false));
    // The ticker writes progress and passes a cancel on to the search.
    let ticker = {
        let (live, stop, done, db) = (live.clone(), stop.clone(), done.clone(), db.clone());
        std::thread::spawn(move || {
            while !done.load(Ordering::Relaxed) {
                std::thread::sleep(TICK);
                live.record(&db);
                if db.cancelling(id).unwrap_or(false) {
                    stop.store(true, Ordering::Relaxed);
                }
            }
        })
    };
    // A panic fails the job, not the worker.
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        tuning::run(&request, live.clone(), stop)
    }))
    .unwrap_or_else(|panic| {
        let why = panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_default();
        Err(quadtune_tune::Error::Search(format!(
            "the tuning panicked: {why}"
        )))
    });
    done.store(true, Ordering::Relaxed);
    let _ = ticker.join();
    let finished = match result {
        Ok(outcome) => {
            // The searches' own counts, which the last progress report may trail.
            let mut st = live.state.lock().unwrap_or_else(|e| e.into_inner());
            for t in &outcome.tunings {
                let best = st.get(&t.axis).map_or(f64::INFINITY, |v| v.1);
                st.insert(t.axis, (t.rollouts, best));
            }
            drop(st);
            live.record(db);
            Ok(Finished {
                gains: outcome.gain_file(&request).to_text(),
                interrupted: outcome.interrupted,
                stopped: outcome.ended().name(),
            })
        }
        Err(e) => {
            live.record(db);
            Err(e.to_string())
        }
    };
    if let Err(e) = db.finish(id, finished) {
        eprintln!("quadtune: job {id}: cannot record its end: {e}");
    }
}
