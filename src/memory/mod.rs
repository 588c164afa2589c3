//! Memory: the paper's memory mechanism as SQLite storage. Episodes, guidance versions, feedback,
//! steps and LLM calls, in the tables of `migrations/` (run at open, WAL mode).
//!
//! `Store` is the transactional side: what the API acknowledges (episodes, guidance, feedback) is
//! committed by these calls before they return. Steps and LLM-call records, which arrive at control
//! rate, go through `writer::StepWriter`, a batching task off the control path. Every statement binds
//! its values; no SQL is ever built from text.

pub mod demos;
mod records;
pub mod writer;

use std::collections::BTreeMap;
use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use crowdsim::{Guidance, Point, Task};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Row, SqlitePool};

use crate::control::Mode;
use crate::llm::record::LlmCallRecord;

pub use records::{
    Channel, EpisodeRow, EpisodeStatus, FeedbackRecord, FeedbackRow, GuidanceVersionRow, StepRecord, StepRow,
};
pub use writer::{StepTrail, StepWriter};

#[derive(Debug, thiserror::Error)]
pub enum MemoryError {
    #[error("database: {0}")]
    Db(#[from] sqlx::Error),
    #[error("migrations: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    /// A row that does not decode: the database was edited by hand or by a newer version.
    #[error("corrupt row in {table}: {reason}")]
    Corrupt { table: &'static str, reason: String },
    #[error("the step writer has shut down")]
    WriterClosed,
    #[error("database file: {0}")]
    Io(String),
}

/// Milliseconds since the Unix epoch, the unit every time column uses.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

/// A new episode as it is first stored, with its guidance version 1.
#[derive(Debug, Clone)]
pub struct NewEpisode<'a> {
    pub id: &'a str,
    pub token_sha256: &'a str,
    pub task: Task,
    pub method: &'a str,
    pub mode: Mode,
    pub llm: &'a str,
    pub landmarks: &'a BTreeMap<String, Point>,
    pub created_at_ms: i64,
}

/// Creates an empty database file readable and writable by its owner only (0600), unless it exists:
/// it holds episode tokens' digests and everything users said. SQLite gives its `-wal` and `-shm`
/// files the same permissions.
fn create_private(path: &Path) -> Result<(), MemoryError> {
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut options, 0o600);
    match options.open(path) {
        Ok(_) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(()),
        Err(e) => Err(MemoryError::Io(format!("creating {}: {e}", path.display()))),
    }
}

#[derive(Clone)]
pub struct Store {
    pool: SqlitePool,
}

impl Store {
    /// Opens (creating if missing) the database at `path` and runs the migrations.
    pub async fn open(path: &Path) -> Result<Store, MemoryError> {
        create_private(path)?;
        let options = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            // NORMAL under WAL loses at most the last transactions on power loss, never consistency;
            // episodes, guidance and feedback are still committed before they are acknowledged.
            .synchronous(SqliteSynchronous::Normal)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(5));
        let pool = SqlitePoolOptions::new().max_connections(4).connect_with(options).await?;
        sqlx::migrate!("./migrations").run(&pool).await?;
        Ok(Store { pool })
    }

    /// Stores the episode and its first guidance version in one transaction.
    pub async fn create_episode(&self, ep: &NewEpisode<'_>, guidance: &Guidance) -> Result<(), MemoryError> {
        let landmarks = json(ep.landmarks);
        let mut tx = self.pool.begin().await?;
        sqlx::query(
            "INSERT INTO episodes (id, token_sha256, task, method, mode, llm, landmarks, status, created_at_ms)
             VALUES (?, ?, ?, ?, ?, ?, ?, 'active', ?)",
        )
        .bind(ep.id)
        .bind(ep.token_sha256)
        .bind(ep.task.to_string())
        .bind(ep.method)
        .bind(ep.mode.as_str())
        .bind(ep.llm)
        .bind(landmarks)
        .bind(ep.created_at_ms)
        .execute(&mut *tx)
        .await?;
        insert_guidance(&mut tx, ep.id, guidance, None, ep.created_at_ms).await?;
        tx.commit().await?;
        Ok(())
    }

    /// Stores a feedback sentence and, when it changed the guidance, the new version, in one
    /// transaction. Returns the feedback's id.
    pub async fn commit_feedback(
        &self,
        fb: &FeedbackRecord,
        new_guidance: Option<&Guidance>,
    ) -> Result<i64, MemoryError> {
        let mut tx = self.pool.begin().await?;
        let row = sqlx::query(
            "INSERT INTO feedback (episode_id, channel, text, parser, understood, changed, clamped,
                                   guidance_version, error, received_at_ms)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(&fb.episode_id)
        .bind(fb.channel.as_str())
        .bind(&fb.text)
        .bind(&fb.parser)
        .bind(&fb.understood)
        .bind(json(&fb.changed))
        .bind(json(&fb.clamped))
        .bind(fb.guidance_version as i64)
        .bind(&fb.error)
        .bind(fb.received_at_ms)
        .fetch_one(&mut *tx)
        .await?;
        let id: i64 = row.try_get("id")?;
        if let Some(g) = new_guidance {
            insert_guidance(&mut tx, &fb.episode_id, g, Some(id), fb.received_at_ms).await?;
        }
        tx.commit().await?;
        Ok(id)
    }

    /// Marks an episode ended. Returns false when it was not active.
    pub async fn end_episode(&self, id: &str, ended_at_ms: i64) -> Result<bool, MemoryError> {
        let done = sqlx::query(
            "UPDATE episodes SET status = 'ended', ended_at_ms = ? WHERE id = ? AND status = 'active'",
        )
        .bind(ended_at_ms)
        .bind(id)
        .execute(&self.pool)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    pub async fn episode(&self, id: &str) -> Result<Option<EpisodeRow>, MemoryError> {
        let row = sqlx::query_as::<_, records::RawEpisode>("SELECT * FROM episodes WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        row.map(EpisodeRow::try_from).transpose()
    }

    /// Episodes, newest first.
    pub async fn episodes(&self, limit: u32) -> Result<Vec<EpisodeRow>, MemoryError> {
        let rows = sqlx::query_as::<_, records::RawEpisode>(
            "SELECT * FROM episodes ORDER BY created_at_ms DESC, id LIMIT ?",
        )
        .bind(limit as i64)
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter().map(EpisodeRow::try_from).collect()
    }

    /// Every guidance version of an episode, oldest first.
    pub async fn guidance_versions(&self, id: &str) -> Result<Vec<GuidanceVersionRow>, MemoryError> {
        self.guidance_versions_after(id, None, u32::MAX).await
    }

    /// Every feedback sentence of an episode, oldest first.
    pub async fn feedback(&self, id: &str) -> Result<Vec<FeedbackRow>, MemoryError> {
        self.feedback_after(id, None, u32::MAX).await
    }

    /// Up to `limit` guidance versions after version `after`, in order.
    pub async fn guidance_versions_after(
        &self,
        id: &str,
        after: Option<u32>,
        limit: u32,
    ) -> Result<Vec<GuidanceVersionRow>, MemoryError> {
        let rows = sqlx::query_as::<_, records::RawGuidanceVersion>(
            "SELECT * FROM guidance_versions WHERE episode_id = ? AND version > ? ORDER BY version LIMIT ?",
        )
        .bind(id)
        .bind(after.map_or(-1, i64::from))
        .bind(i64::from(limit))
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter().map(GuidanceVersionRow::try_from).collect()
    }

    /// Up to `limit` feedback sentences with `id > after`, oldest first.
    pub async fn feedback_after(
        &self,
        id: &str,
        after: Option<i64>,
        limit: u32,
    ) -> Result<Vec<FeedbackRow>, MemoryError> {
        let rows = sqlx::query_as::<_, records::RawFeedback>(
            "SELECT * FROM feedback WHERE episode_id = ? AND id > ? ORDER BY id LIMIT ?",
        )
        .bind(id)
        .bind(after.unwrap_or(-1))
        .bind(i64::from(limit))
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter().map(FeedbackRow::try_from).collect()
    }

    /// Up to `limit` steps with `seq > after`, in order.
    pub async fn steps(&self, id: &str, after: Option<u64>, limit: u32) -> Result<Vec<StepRow>, MemoryError> {
        let after = after.map(|a| a as i64).unwrap_or(-1);
        let rows = sqlx::query_as::<_, records::RawStep>(
            "SELECT * FROM steps WHERE episode_id = ? AND seq > ? ORDER BY seq LIMIT ?",
        )
        .bind(id)
        .bind(after)
        .bind(limit as i64)
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter().map(StepRow::try_from).collect()
    }

    /// Step numbers below this may have been issued (`migrations/0003_seq_reservations.sql`).
    pub async fn seq_reserved(&self, id: &str) -> Result<u64, MemoryError> {
        let row = sqlx::query("SELECT seq_reserved FROM episodes WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        let seq: i64 = match row {
            Some(r) => r.try_get("seq_reserved")?,
            None => 0,
        };
        Ok(seq.max(0) as u64)
    }

    /// Records that step numbers below `below` may be issued; committed before the first of them is.
    pub async fn reserve_seqs(&self, id: &str, below: u64) -> Result<(), MemoryError> {
        sqlx::query("UPDATE episodes SET seq_reserved = MAX(seq_reserved, ?) WHERE id = ?")
            .bind(below as i64)
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// At a clean stop: exactly the numbers below `next` were issued.
    pub async fn release_seqs(&self, id: &str, next: u64) -> Result<(), MemoryError> {
        sqlx::query("UPDATE episodes SET seq_reserved = ? WHERE id = ?")
            .bind(next as i64)
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// The highest stored step number of an episode.
    pub async fn last_seq(&self, id: &str) -> Result<Option<u64>, MemoryError> {
        let row = sqlx::query("SELECT MAX(seq) AS seq FROM steps WHERE episode_id = ?")
            .bind(id)
            .fetch_one(&self.pool)
            .await?;
        let seq: Option<i64> = row.try_get("seq")?;
        Ok(seq.map(|s| s as u64))
    }

    pub(crate) async fn insert_steps(&self, steps: &[StepRecord]) -> Result<(), MemoryError> {
        let mut tx = self.pool.begin().await?;
        for s in steps {
            let [rl_vx, rl_vy] = split(s.sources.rl);
            let [lm_vx, lm_vy] = split(s.sources.lm);
            let [w_rl, w_lm] = split(s.sources.weights);
            // OR IGNORE: a step re-sent after a writer retry must not fail the whole batch.
            sqlx::query(
                "INSERT OR IGNORE INTO steps (episode_id, seq, t, observation, guidance_version, rl_vx, rl_vy,
                    lm_vx, lm_vy, w_rl, w_lm, lm_age_s, vx, vy, safety, latency_us, created_at_ms)
                 VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(&*s.episode_id)
            .bind(s.seq as i64)
            .bind(s.t)
            .bind(&s.observation_json)
            .bind(s.guidance_version as i64)
            .bind(rl_vx)
            .bind(rl_vy)
            .bind(lm_vx)
            .bind(lm_vy)
            .bind(w_rl)
            .bind(w_lm)
            .bind(s.sources.lm_age_s)
            .bind(s.vx)
            .bind(s.vy)
            .bind(&s.safety)
            .bind(s.latency_us as i64)
            .bind(s.created_at_ms)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    pub(crate) async fn insert_llm_calls(&self, calls: &[LlmCallRecord]) -> Result<(), MemoryError> {
        let mut tx = self.pool.begin().await?;
        for c in calls {
            sqlx::query(
                "INSERT INTO llm_calls (role, model, started_at_ms, latency_ms, attempts, prompt_tokens,
                    completion_tokens, outcome, error, prompt_sha256)
                 VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(c.role.as_str())
            .bind(&c.model)
            .bind(c.started_at_ms as i64)
            .bind(c.latency_ms as i64)
            .bind(c.attempts as i64)
            .bind(c.prompt_tokens.map(i64::from))
            .bind(c.completion_tokens.map(i64::from))
            .bind(c.outcome.as_str())
            .bind(&c.error)
            .bind(&c.prompt_hash)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// Stores demonstrations in one transaction.
    pub async fn insert_demonstrations(&self, demos: &[demos::Demonstration]) -> Result<(), MemoryError> {
        let now = now_ms();
        let mut tx = self.pool.begin().await?;
        for d in demos {
            let s = &d.situation;
            sqlx::query(
                "INSERT INTO demonstrations (method, task, seed, step, target_distance, nearest_gap, \
                 nearest_bearing, social_distance, max_speed, norm, forward, lateral, created_at_ms) \
                 VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(&d.method)
            .bind(s.task.to_string())
            .bind(d.seed as i64)
            .bind(d.step as i64)
            .bind(s.target_distance)
            .bind(s.nearest_gap)
            .bind(s.nearest_bearing)
            .bind(s.social_distance)
            .bind(s.max_speed)
            .bind(s.norm.to_string())
            .bind(d.forward)
            .bind(d.lateral)
            .bind(now)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// Up to `limit` demonstrations, oldest first.
    pub async fn demonstrations(&self, limit: u32) -> Result<Vec<demos::Demonstration>, MemoryError> {
        let rows = sqlx::query("SELECT * FROM demonstrations ORDER BY id LIMIT ?")
            .bind(i64::from(limit))
            .fetch_all(&self.pool)
            .await?;
        rows.iter()
            .map(|r| {
                let corrupt = |reason: String| MemoryError::Corrupt { table: "demonstrations", reason };
                let task: String = r.try_get("task")?;
                let norm: String = r.try_get("norm")?;
                let norm = match norm.as_str() {
                    "pedestrian_first" => crowdsim::Norm::PedestrianFirst,
                    "robot_first" => crowdsim::Norm::RobotFirst,
                    other => return Err(corrupt(format!("norm `{other}`"))),
                };
                Ok(demos::Demonstration {
                    method: r.try_get("method")?,
                    seed: r.try_get::<i64, _>("seed")? as u64,
                    step: r.try_get::<i64, _>("step")? as u64,
                    situation: demos::Situation {
                        task: Task::from_str(&task).map_err(corrupt)?,
                        target_distance: r.try_get("target_distance")?,
                        nearest_gap: r.try_get("nearest_gap")?,
                        nearest_bearing: r.try_get("nearest_bearing")?,
                        social_distance: r.try_get("social_distance")?,
                        max_speed: r.try_get("max_speed")?,
                        norm,
                    },
                    forward: r.try_get("forward")?,
                    lateral: r.try_get("lateral")?,
                })
            })
            .collect()
    }

    /// How many LLM calls are stored (for tests and `/readyz`-style checks).
    pub async fn llm_call_count(&self) -> Result<u64, MemoryError> {
        let row = sqlx::query("SELECT COUNT(*) AS n FROM llm_calls").fetch_one(&self.pool).await?;
        let n: i64 = row.try_get("n")?;
        Ok(n as u64)
    }

    /// Retention: deletes every episode that ended before `cutoff_ms`, with its steps, feedback and
    /// guidance versions, and the LLM call records started before it; active episodes are never
    /// touched. Returns how many episodes went. The freed pages are reused by later writes (the
    /// file does not shrink; `VACUUM` on a stopped server returns them to the disk).
    pub async fn delete_ended_before(&self, cutoff_ms: i64) -> Result<u64, MemoryError> {
        let mut tx = self.pool.begin().await?;
        let old = "SELECT id FROM episodes WHERE status = 'ended' AND ended_at_ms < ?";
        for table in ["steps", "guidance_versions", "feedback"] {
            sqlx::query(&format!("DELETE FROM {table} WHERE episode_id IN ({old})"))
                .bind(cutoff_ms)
                .execute(&mut *tx)
                .await?;
        }
        let gone = sqlx::query("DELETE FROM episodes WHERE status = 'ended' AND ended_at_ms < ?")
            .bind(cutoff_ms)
            .execute(&mut *tx)
            .await?
            .rows_affected();
        sqlx::query("DELETE FROM llm_calls WHERE started_at_ms < ?")
            .bind(cutoff_ms)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        // Keeps the WAL from growing with the deletions; the planner's statistics stay current.
        sqlx::query("PRAGMA wal_checkpoint(PASSIVE)").execute(&self.pool).await?;
        sqlx::query("PRAGMA optimize").execute(&self.pool).await?;
        Ok(gone)
    }

    /// A trivial query: the database answers.
    pub async fn ping(&self) -> Result<(), MemoryError> {
        sqlx::query("SELECT 1").execute(&self.pool).await?;
        Ok(())
    }

    /// Checkpoints the WAL into the main file and closes every connection.
    pub async fn close(&self) {
        if let Err(e) = sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)").execute(&self.pool).await {
            tracing::warn!(error = %e, "WAL checkpoint at close failed");
        }
        self.pool.close().await;
    }
}

async fn insert_guidance(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    episode_id: &str,
    g: &Guidance,
    feedback_id: Option<i64>,
    at_ms: i64,
) -> Result<(), MemoryError> {
    sqlx::query(
        "INSERT INTO guidance_versions (episode_id, version, guidance, feedback_id, created_at_ms) VALUES (?, ?, ?, ?, ?)",
    )
    .bind(episode_id)
    .bind(g.version as i64)
    .bind(json(g))
    .bind(feedback_id)
    .bind(at_ms)
    .execute(&mut **tx)
    .await?;
    Ok(())
}

fn json<T: serde::Serialize + ?Sized>(v: &T) -> String {
    // Serialising our own plain data types cannot fail (no maps with non-string keys, no I/O).
    serde_json::to_string(v).unwrap_or_else(|_| "null".to_string())
}

fn split(v: Option<[f64; 2]>) -> [Option<f64>; 2] {
    match v {
        Some([a, b]) => [Some(a), Some(b)],
        None => [None, None],
    }
}

impl FromStr for EpisodeStatus {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "active" => Ok(EpisodeStatus::Active),
            "ended" => Ok(EpisodeStatus::Ended),
            other => Err(format!("unknown status `{other}`")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::Sources;
    use std::sync::Arc;

    #[cfg(unix)]
    #[tokio::test]
    async fn a_new_database_file_is_private_to_its_owner() {
        use std::os::unix::fs::PermissionsExt;
        let (dir, store) = store().await;
        store.close().await;
        let mode = std::fs::metadata(dir.path().join("m.db")).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o600, "{mode:o}");
    }

    async fn store() -> (tempfile::TempDir, Store) {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("m.db")).await.unwrap();
        (dir, store)
    }

    #[tokio::test]
    async fn retention_deletes_only_episodes_that_ended_before_the_cutoff() {
        let (_dir, store) = store().await;
        let landmarks = BTreeMap::new();
        let g = Guidance::default_for(Task::P2p);
        for (id, ended) in [("old", Some(100)), ("recent", Some(5_000)), ("live", None)] {
            store.create_episode(&NewEpisode { id, ..episode(&landmarks) }, &g).await.unwrap();
            let fb = FeedbackRecord {
                episode_id: id.into(),
                channel: Channel::Rest,
                text: "slow down".into(),
                parser: "offline".into(),
                understood: "nothing".into(),
                changed: vec![],
                clamped: vec![],
                guidance_version: 1,
                error: None,
                received_at_ms: 2,
            };
            store.commit_feedback(&fb, None).await.unwrap();
            if let Some(at) = ended {
                store.end_episode(id, at).await.unwrap();
            }
        }
        assert_eq!(store.delete_ended_before(1_000).await.unwrap(), 1);
        assert!(store.episode("old").await.unwrap().is_none());
        assert!(
            store.feedback("old").await.unwrap().is_empty()
                && store.guidance_versions("old").await.unwrap().is_empty()
        );
        for kept in ["recent", "live"] {
            assert!(store.episode(kept).await.unwrap().is_some(), "{kept} is kept");
            assert_eq!(store.feedback(kept).await.unwrap().len(), 1);
        }
        assert_eq!(store.delete_ended_before(1_000).await.unwrap(), 0, "nothing twice");
    }

    fn episode<'a>(landmarks: &'a BTreeMap<String, Point>) -> NewEpisode<'a> {
        NewEpisode {
            id: "ep1",
            token_sha256: "00",
            task: Task::P2p,
            method: "orca",
            mode: Mode::Realtime,
            llm: "offline",
            landmarks,
            created_at_ms: 1,
        }
    }

    #[tokio::test]
    async fn an_episode_and_its_feedback_read_back_as_written() {
        let (_dir, store) = store().await;
        let landmarks = BTreeMap::from([("door".to_string(), Point::new(3.0, 4.0))]);
        let g1 = Guidance::default_for(Task::P2p);
        store.create_episode(&episode(&landmarks), &g1).await.unwrap();
        let mut g2 = g1.clone();
        g2.version = 2;
        g2.social_distance_m = 1.5;
        let fb = FeedbackRecord {
            episode_id: "ep1".into(),
            channel: Channel::Rest,
            text: "keep 1.5 m".into(),
            parser: "offline".into(),
            understood: "social distance 1.5 m".into(),
            changed: vec![crowdsim::Field::SocialDistanceM],
            clamped: vec![],
            guidance_version: 2,
            error: None,
            received_at_ms: 2,
        };
        let id = store.commit_feedback(&fb, Some(&g2)).await.unwrap();
        let ep = store.episode("ep1").await.unwrap().unwrap();
        assert_eq!(ep.landmarks, landmarks);
        assert_eq!(ep.status, EpisodeStatus::Active);
        let versions = store.guidance_versions("ep1").await.unwrap();
        assert_eq!(versions.len(), 2);
        assert_eq!(versions[1].guidance, g2);
        assert_eq!(versions[1].feedback_id, Some(id));
        let feedback = store.feedback("ep1").await.unwrap();
        assert_eq!(feedback[0].changed, vec![crowdsim::Field::SocialDistanceM]);
        assert!(store.end_episode("ep1", 3).await.unwrap());
        assert!(!store.end_episode("ep1", 4).await.unwrap(), "ending twice reports it");
    }

    #[tokio::test]
    async fn steps_page_by_sequence_number() {
        let (_dir, store) = store().await;
        let landmarks = BTreeMap::new();
        store.create_episode(&episode(&landmarks), &Guidance::default_for(Task::P2p)).await.unwrap();
        let obs = r#"{"t":0.0,"robot":{"px":0,"py":0,"vx":0,"vy":0,"radius":0.3},"humans":[]}"#;
        let steps: Vec<StepRecord> = (0..10)
            .map(|seq| StepRecord {
                episode_id: Arc::from("ep1"),
                seq,
                t: seq as f64 * 0.25,
                observation_json: obs.to_string(),
                guidance_version: 1,
                sources: Sources { rl: Some([0.1, 0.2]), ..Default::default() },
                vx: 0.1,
                vy: 0.2,
                safety: "none".into(),
                latency_us: 5,
                created_at_ms: 1,
            })
            .collect();
        store.insert_steps(&steps).await.unwrap();
        let page = store.steps("ep1", Some(3), 4).await.unwrap();
        assert_eq!(page.iter().map(|s| s.seq).collect::<Vec<_>>(), vec![4, 5, 6, 7]);
        assert_eq!(page[0].sources.rl, Some([0.1, 0.2]));
        assert_eq!(store.last_seq("ep1").await.unwrap(), Some(9));
    }
}
