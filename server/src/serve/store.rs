//! The session store: an embedded SQLite database of sessions and their
//! events, beside the session directories that hold logs and results.
//!
//! One connection behind a mutex: writes are small and rare (state changes,
//! warnings), so there is nothing to gain from a pool.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::Context;
use rusqlite::{Connection, OptionalExtension, params};
use serde::Serialize;

/// Where a session is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum State {
    /// Created, no log yet.
    Created,
    /// A log is arriving or waiting to be processed.
    Queued,
    /// The engine is running.
    Running,
    /// Results are written.
    Finished,
    /// The run stopped with an error (see `error`).
    Failed,
    /// The server stopped while it ran; rerun to finish it.
    Interrupted,
}

impl State {
    fn as_str(self) -> &'static str {
        match self {
            Self::Created => "created",
            Self::Queued => "queued",
            Self::Running => "running",
            Self::Finished => "finished",
            Self::Failed => "failed",
            Self::Interrupted => "interrupted",
        }
    }

    fn parse(s: &str) -> Self {
        match s {
            "created" => Self::Created,
            "queued" => Self::Queued,
            "running" => Self::Running,
            "finished" => Self::Finished,
            "failed" => Self::Failed,
            _ => Self::Interrupted,
        }
    }
}

/// A session as stored.
#[derive(Debug, Clone, Serialize)]
pub struct SessionRow {
    /// Opaque id (16 hex digits).
    pub id: String,
    /// Name given at creation.
    pub name: String,
    /// Pipeline mode.
    pub mode: String,
    /// State.
    pub state: State,
    /// Creation time, Unix seconds.
    pub created_s: i64,
    /// Error message of a failed run.
    pub error: Option<String>,
    /// Bytes of log stored.
    pub log_bytes: u64,
    /// The summary of a finished run (summary.json).
    pub summary: Option<serde_json::Value>,
}

/// The most warnings a session shows (the engine repeats one at each
/// power of two of its count, so 20 cover a million scans of one kind).
pub const MAX_WARNINGS: usize = 20;

/// The database and the data directory.
#[derive(Debug)]
pub struct Store {
    db: Mutex<Connection>,
    root: PathBuf,
}

fn now_s() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() as i64)
}

impl Store {
    /// Opens (or creates) the store in `root`.
    pub fn open(root: &Path) -> anyhow::Result<Self> {
        std::fs::create_dir_all(root.join("sessions"))
            .with_context(|| format!("cannot create {}", root.display()))?;
        let db = Connection::open(root.join("mapwright.sqlite"))
            .with_context(|| format!("cannot open the database in {}", root.display()))?;
        db.execute_batch(
            "PRAGMA journal_mode = WAL;
             PRAGMA synchronous = NORMAL;
             CREATE TABLE IF NOT EXISTS sessions (
                 id TEXT PRIMARY KEY,
                 name TEXT NOT NULL,
                 mode TEXT NOT NULL,
                 config TEXT NOT NULL,
                 state TEXT NOT NULL,
                 created_s INTEGER NOT NULL,
                 error TEXT,
                 log_bytes INTEGER NOT NULL DEFAULT 0,
                 summary TEXT
             );
             CREATE TABLE IF NOT EXISTS events (
                 session TEXT NOT NULL,
                 time_s INTEGER NOT NULL,
                 kind TEXT NOT NULL,
                 message TEXT NOT NULL
             );
             CREATE INDEX IF NOT EXISTS events_by_session ON events(session);",
        )?;
        Ok(Self {
            db: Mutex::new(db),
            root: root.to_path_buf(),
        })
    }

    fn db(&self) -> std::sync::MutexGuard<'_, Connection> {
        // A panic while holding the lock cannot leave SQLite inconsistent
        // (each statement is atomic), so a poisoned lock is still usable.
        self.db.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The directory of a session's files.
    pub fn dir(&self, id: &str) -> PathBuf {
        self.root.join("sessions").join(id)
    }

    /// Where a session's last run stored its live-view snapshot.
    pub fn snapshot_path(&self, id: &str) -> PathBuf {
        self.dir(id).join("snapshot.bin")
    }

    /// Marks sessions that were queued or running when the server stopped.
    pub fn mark_interrupted(&self) -> anyhow::Result<usize> {
        Ok(self.db().execute(
            "UPDATE sessions SET state = 'interrupted' WHERE state IN ('queued', 'running')",
            [],
        )?)
    }

    /// Creates a session; returns its id.
    pub fn create(&self, name: &str, mode: &str, config_toml: &str) -> anyhow::Result<String> {
        let id = format!("{:016x}", rand::random::<u64>());
        std::fs::create_dir_all(self.dir(&id))?;
        self.db().execute(
            "INSERT INTO sessions (id, name, mode, config, state, created_s) VALUES (?1, ?2, ?3, ?4, 'created', ?5)",
            params![id, name, mode, config_toml, now_s()],
        )?;
        Ok(id)
    }

    /// The configuration TOML of a session.
    pub fn config(&self, id: &str) -> anyhow::Result<Option<String>> {
        Ok(self
            .db()
            .query_row("SELECT config FROM sessions WHERE id = ?1", [id], |r| {
                r.get(0)
            })
            .optional()?)
    }

    /// Replaces a session's mode and configuration (a rerun in new ones).
    pub fn set_options(&self, id: &str, mode: &str, config_toml: &str) -> anyhow::Result<()> {
        self.db().execute(
            "UPDATE sessions SET mode = ?2, config = ?3 WHERE id = ?1",
            params![id, mode, config_toml],
        )?;
        Ok(())
    }

    /// Sets a session's state (and error message).
    pub fn set_state(&self, id: &str, state: State, error: Option<&str>) -> anyhow::Result<()> {
        let db = self.db();
        db.execute(
            "UPDATE sessions SET state = ?2, error = ?3 WHERE id = ?1",
            params![id, state.as_str(), error],
        )?;
        db.execute(
            "INSERT INTO events (session, time_s, kind, message) VALUES (?1, ?2, 'state', ?3)",
            params![
                id,
                now_s(),
                error.map_or(state.as_str().to_string(), |e| format!(
                    "{}: {e}",
                    state.as_str()
                ))
            ],
        )?;
        Ok(())
    }

    /// Records the stored log size.
    pub fn set_log_bytes(&self, id: &str, bytes: u64) -> anyhow::Result<()> {
        self.db().execute(
            "UPDATE sessions SET log_bytes = ?2 WHERE id = ?1",
            params![id, bytes as i64],
        )?;
        Ok(())
    }

    /// Records the summary of a finished run.
    pub fn set_summary(&self, id: &str, summary: &serde_json::Value) -> anyhow::Result<()> {
        self.db().execute(
            "UPDATE sessions SET summary = ?2 WHERE id = ?1",
            params![id, summary.to_string()],
        )?;
        Ok(())
    }

    /// Records a warning of a run.
    pub fn add_event(&self, id: &str, kind: &str, message: &str) -> anyhow::Result<()> {
        self.db().execute(
            "INSERT INTO events (session, time_s, kind, message) VALUES (?1, ?2, ?3, ?4)",
            params![id, now_s(), kind, message],
        )?;
        Ok(())
    }

    /// The warnings of a session's latest run (the engine's, e.g. scans it
    /// skipped), oldest first, at most [`MAX_WARNINGS`] of the newest.
    pub fn warnings(&self, id: &str) -> anyhow::Result<Vec<String>> {
        let db = self.db();
        let mut stmt = db.prepare_cached(
            "SELECT message FROM (
                 SELECT rowid, message FROM events
                 WHERE session = ?1 AND kind = 'warning' AND rowid > COALESCE(
                     (SELECT MAX(rowid) FROM events
                      WHERE session = ?1 AND kind = 'state' AND message = 'running'), 0)
                 ORDER BY rowid DESC LIMIT ?2)
             ORDER BY rowid",
        )?;
        let rows = stmt.query_map(params![id, MAX_WARNINGS], |r| r.get(0))?;
        Ok(rows.collect::<Result<Vec<String>, _>>()?)
    }

    /// One session.
    pub fn get(&self, id: &str) -> anyhow::Result<Option<SessionRow>> {
        Ok(self
            .db()
            .query_row(
                "SELECT id, name, mode, state, created_s, error, log_bytes, summary FROM sessions WHERE id = ?1",
                [id],
                row,
            )
            .optional()?)
    }

    /// All sessions, newest first.
    pub fn list(&self) -> anyhow::Result<Vec<SessionRow>> {
        let db = self.db();
        let mut stmt = db.prepare(
            "SELECT id, name, mode, state, created_s, error, log_bytes, summary FROM sessions ORDER BY created_s DESC, id",
        )?;
        let rows = stmt.query_map([], row)?.collect::<Result<Vec<_>, _>>()?;
        Ok(rows)
    }

    /// Deletes a session and its files.
    pub fn delete(&self, id: &str) -> anyhow::Result<bool> {
        let n = {
            let db = self.db();
            db.execute("DELETE FROM events WHERE session = ?1", [id])?;
            db.execute("DELETE FROM sessions WHERE id = ?1", [id])?
        };
        let dir = self.dir(id);
        if dir.exists() {
            std::fs::remove_dir_all(&dir)
                .with_context(|| format!("cannot remove {}", dir.display()))?;
        }
        Ok(n > 0)
    }
}

fn row(r: &rusqlite::Row<'_>) -> rusqlite::Result<SessionRow> {
    let state: String = r.get(3)?;
    let summary: Option<String> = r.get(7)?;
    Ok(SessionRow {
        id: r.get(0)?,
        name: r.get(1)?,
        mode: r.get(2)?,
        state: State::parse(&state),
        created_s: r.get(4)?,
        error: r.get(5)?,
        log_bytes: r.get::<_, i64>(6)?.max(0) as u64,
        summary: summary.and_then(|s| serde_json::from_str(&s).ok()),
    })
}

/// True for ids this server could have made: no path tricks get through.
pub fn valid_id(id: &str) -> bool {
    id.len() == 16
        && id
            .bytes()
            .all(|b| b.is_ascii_hexdigit() && !b.is_ascii_uppercase())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stored_summary_reads_back_its_figures_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let id = store.create("s", "baseline", "").unwrap();
        // A value whose nearest decimal the fast float parser misses by
        // one ulp (the sample's map entropy once).
        let x = -2.628_404_007_267_368_2_f64;
        store
            .set_summary(&id, &serde_json::json!({ "mean_entropy": x }))
            .unwrap();
        let row = store.get(&id).unwrap().unwrap();
        let back = row.summary.unwrap()["mean_entropy"].as_f64().unwrap();
        assert_eq!(back.to_bits(), x.to_bits());
    }
}
