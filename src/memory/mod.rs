//! Memory: the paper's memory mechanism as a database. Episodes, guidance versions, feedback,
//! steps and LLM calls, in the tables of `migrations/` (run at open). Two backends sit behind one
//! `Store`: an SQLite file (the embedded default, WAL mode) and a PostgreSQL server (`--db
//! postgres://...`), each with its migrations in `migrations/<backend>/` at the same versions.
//!
//! `Store` is the transactional side: what the API acknowledges (episodes, guidance, feedback) is
//! committed by these calls before they return. Steps and LLM-call records, which arrive at control
//! rate, go through `writer::StepWriter`, a batching task off the control path. Every statement binds
//! its values; no value is ever written into SQL text. The statements are written once, in the SQL
//! both dialects read (`$n` placeholders, `ON CONFLICT`, `RETURNING`), and compiled once per backend
//! by `on_pool!`, so each is type-checked against its own driver; the one exception is the steps'
//! multi-row INSERT, made from placeholders alone, once per row count and backend. Nothing here
//! assumes that this process is the database's only client: every change is one statement or one
//! transaction.

pub mod demos;
mod location;
mod migrations;
mod records;
pub mod writer;

use std::collections::BTreeMap;
use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use crowdsim::{Guidance, Point, Task};
use sqlx::postgres::{PgConnectOptions, PgPool, PgPoolOptions};
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
use sqlx::{ConnectOptions, Connection, Row};

use crate::control::{Method, Mode};
use crate::llm::record::LlmCallRecord;

pub use location::DbLocation;
pub use records::{
    Channel, EpisodeRow, EpisodeStatus, FeedbackRecord, FeedbackRow, GuidanceVersionRow, LlmCallRow,
    StepRecord, StepRow,
};
pub use writer::{StepTrail, StepWriter, WriterSettings};

/// Connections one server keeps to a PostgreSQL server: the step writer's transaction, the
/// acknowledged writes and the reads of a busy replica at once, while three replicas stay far below
/// PostgreSQL's default `max_connections` (100).
const POSTGRES_CONNECTIONS: u32 = 8;

/// How long opening a PostgreSQL database, or waiting for a free connection, may take before it is
/// an error: long enough for a server across a network, short enough that a wrong `--db` fails at
/// start rather than hangs.
const POSTGRES_CONNECT_TIMEOUT: Duration = Duration::from_secs(10);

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
    #[error("no connection to the database within {0:?}")]
    ConnectTimeout(Duration),
}

/// Milliseconds since the Unix epoch, the unit every time column uses.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

/// The replica holding an episode's lease, as its replica row says.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LeaseHolder {
    pub replica: String,
    pub url: Option<String>,
    pub expires_at_ms: i64,
}

/// A new episode as it is first stored, with its guidance version 1.
#[derive(Debug, Clone)]
pub struct NewEpisode<'a> {
    pub id: &'a str,
    pub token_sha256: &'a str,
    pub task: Task,
    pub method: Method,
    pub mode: Mode,
    pub llm: &'a str,
    pub landmarks: &'a BTreeMap<String, Point>,
    /// Stored only when it is not the default holonomic robot.
    pub kinematics: crowdsim::Kinematics,
    pub created_at_ms: i64,
    /// The replica that runs it, holding its lease from the start.
    pub lease_owner: &'a str,
    /// The address that created it, when known.
    pub client_addr: Option<std::net::IpAddr>,
    /// SHA-256 (hex) of its read-only watch token.
    pub watch_token_sha256: &'a str,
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

/// The open pool of whichever backend the store runs on.
#[derive(Clone)]
enum Pool {
    Sqlite(SqlitePool),
    Postgres(PgPool),
}

/// Evaluates `$body` with `$pool` bound to the store's concrete pool, once per backend: the same
/// statement text, compiled and type-checked against each driver.
macro_rules! on_pool {
    ($store:expr, $pool:ident => $body:expr) => {
        match &$store.pool {
            Pool::Sqlite($pool) => $body,
            Pool::Postgres($pool) => $body,
        }
    };
}

#[derive(Clone)]
pub struct Store {
    pool: Pool,
}

impl Store {
    /// Opens the database `db` names (an SQLite file is created if missing) and runs its backend's
    /// migrations.
    pub async fn connect(db: &DbLocation) -> Result<Store, MemoryError> {
        match db {
            DbLocation::Sqlite(path) => Store::open(path).await,
            DbLocation::Postgres(url) => Store::open_postgres(url).await,
        }
    }

    /// Opens (creating if missing) the SQLite database at `path` and runs the migrations.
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
        migrations::SQLITE.migrator().await?.run(&pool).await?;
        Ok(Store { pool: Pool::Sqlite(pool) })
    }

    /// Connects to the PostgreSQL database at `url` and runs the migrations. Several servers may
    /// open one database at once: the migrator holds PostgreSQL's advisory lock while it runs.
    async fn open_postgres(url: &str) -> Result<Store, MemoryError> {
        let options = PgConnectOptions::from_str(url)?;
        // One connection first, so that an unreachable server or a refused login is reported as
        // itself; the pool would retry a refused connection until its timeout and say only that.
        let probe = tokio::time::timeout(POSTGRES_CONNECT_TIMEOUT, options.connect())
            .await
            .map_err(|_| MemoryError::ConnectTimeout(POSTGRES_CONNECT_TIMEOUT))??;
        probe.close().await?;
        let pool = PgPoolOptions::new()
            .max_connections(POSTGRES_CONNECTIONS)
            .acquire_timeout(POSTGRES_CONNECT_TIMEOUT)
            .connect_with(options)
            .await?;
        migrations::POSTGRES.migrator().await?.run(&pool).await?;
        Ok(Store { pool: Pool::Postgres(pool) })
    }

    /// `sqlite` or `postgres`.
    pub fn backend(&self) -> &'static str {
        match self.pool {
            Pool::Sqlite(_) => "sqlite",
            Pool::Postgres(_) => "postgres",
        }
    }

    /// Stores the episode and its first guidance version in one transaction.
    pub async fn create_episode(&self, ep: &NewEpisode<'_>, guidance: &Guidance) -> Result<(), MemoryError> {
        let landmarks = json(ep.landmarks);
        let kinematics = (ep.kinematics != crowdsim::Kinematics::default()).then(|| json(&ep.kinematics));
        on_pool!(self, pool => {
            let mut tx = pool.begin().await?;
            sqlx::query(
                "INSERT INTO episodes (id, token_sha256, task, method, mode, llm, landmarks, status, created_at_ms,
                                       lease_owner, client_addr, watch_token_sha256, kinematics)
                 VALUES ($1, $2, $3, $4, $5, $6, $7, 'active', $8, $9, $10, $11, $12)",
            )
            .bind(ep.id)
            .bind(ep.token_sha256)
            .bind(ep.task.to_string())
            .bind(ep.method.name())
            .bind(ep.mode.as_str())
            .bind(ep.llm)
            .bind(&landmarks)
            .bind(ep.created_at_ms)
            .bind(ep.lease_owner)
            .bind(ep.client_addr.map(|a| a.to_string()))
            .bind(ep.watch_token_sha256)
            .bind(&kinematics)
            .execute(&mut *tx)
            .await?;
            insert_guidance(ep.id, guidance, None, ep.created_at_ms).execute(&mut *tx).await?;
            tx.commit().await?;
        });
        Ok(())
    }

    /// Stores a feedback sentence and, when it changed the guidance, the new version, in one
    /// transaction. Returns the feedback's id.
    pub async fn commit_feedback(
        &self,
        fb: &FeedbackRecord,
        new_guidance: Option<&Guidance>,
    ) -> Result<i64, MemoryError> {
        let (changed, clamped) = (json(&fb.changed), json(&fb.clamped));
        let id = on_pool!(self, pool => {
            let mut tx = pool.begin().await?;
            let row = sqlx::query(
                "INSERT INTO feedback (episode_id, channel, text, parser, understood, changed, clamped,
                                       guidance_version, error, received_at_ms)
                 VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10) RETURNING id",
            )
            .bind(&fb.episode_id)
            .bind(fb.channel.as_str())
            .bind(&fb.text)
            .bind(&fb.parser)
            .bind(&fb.understood)
            .bind(&changed)
            .bind(&clamped)
            .bind(i64::from(fb.guidance_version))
            .bind(&fb.error)
            .bind(fb.received_at_ms)
            .fetch_one(&mut *tx)
            .await?;
            let id: i64 = row.try_get("id")?;
            if let Some(g) = new_guidance {
                insert_guidance(&fb.episode_id, g, Some(id), fb.received_at_ms).execute(&mut *tx).await?;
            }
            tx.commit().await?;
            id
        });
        Ok(id)
    }

    /// Marks an episode ended. Returns false when it was not active.
    pub async fn end_episode(&self, id: &str, ended_at_ms: i64) -> Result<bool, MemoryError> {
        let done = on_pool!(self, pool => sqlx::query(
            "UPDATE episodes SET status = 'ended', ended_at_ms = $1 WHERE id = $2 AND status = 'active'",
        )
        .bind(ended_at_ms)
        .bind(id)
        .execute(pool)
        .await?
        .rows_affected());
        Ok(done == 1)
    }

    pub async fn episode(&self, id: &str) -> Result<Option<EpisodeRow>, MemoryError> {
        let row = on_pool!(self, pool => sqlx::query_as::<_, records::RawEpisode>(
            "SELECT * FROM episodes WHERE id = $1",
        )
        .bind(id)
        .fetch_optional(pool)
        .await?);
        row.map(EpisodeRow::try_from).transpose()
    }

    /// Episodes, newest first.
    pub async fn episodes(&self, limit: u32) -> Result<Vec<EpisodeRow>, MemoryError> {
        let rows = on_pool!(self, pool => sqlx::query_as::<_, records::RawEpisode>(
            "SELECT * FROM episodes ORDER BY created_at_ms DESC, id LIMIT $1",
        )
        .bind(i64::from(limit))
        .fetch_all(pool)
        .await?);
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
        let rows = on_pool!(self, pool => sqlx::query_as::<_, records::RawGuidanceVersion>(
            "SELECT * FROM guidance_versions WHERE episode_id = $1 AND version > $2 ORDER BY version LIMIT $3",
        )
        .bind(id)
        .bind(after.map_or(-1, i64::from))
        .bind(i64::from(limit))
        .fetch_all(pool)
        .await?);
        rows.into_iter().map(GuidanceVersionRow::try_from).collect()
    }

    /// Up to `limit` feedback sentences with `id > after`, oldest first.
    pub async fn feedback_after(
        &self,
        id: &str,
        after: Option<i64>,
        limit: u32,
    ) -> Result<Vec<FeedbackRow>, MemoryError> {
        let rows = on_pool!(self, pool => sqlx::query_as::<_, records::RawFeedback>(
            "SELECT * FROM feedback WHERE episode_id = $1 AND id > $2 ORDER BY id LIMIT $3",
        )
        .bind(id)
        .bind(after.unwrap_or(-1))
        .bind(i64::from(limit))
        .fetch_all(pool)
        .await?);
        rows.into_iter().map(FeedbackRow::try_from).collect()
    }

    /// Up to `limit` steps with `seq > after`, in order.
    pub async fn steps(&self, id: &str, after: Option<u64>, limit: u32) -> Result<Vec<StepRow>, MemoryError> {
        // Stored numbers are below 2^63: a cursor at or past that has nothing after it (it must not
        // wrap to a negative number and start from the beginning).
        let after = match after.map(i64::try_from) {
            None => -1,
            Some(Ok(after)) => after,
            Some(Err(_)) => return Ok(Vec::new()),
        };
        let rows = on_pool!(self, pool => sqlx::query_as::<_, records::RawStep>(
            "SELECT * FROM steps WHERE episode_id = $1 AND seq > $2 ORDER BY seq LIMIT $3",
        )
        .bind(id)
        .bind(after)
        .bind(i64::from(limit))
        .fetch_all(pool)
        .await?);
        rows.into_iter().map(StepRow::try_from).collect()
    }

    /// Step numbers below this may have been issued (`migrations/*/0003_seq_reservations.sql`).
    pub async fn seq_reserved(&self, id: &str) -> Result<u64, MemoryError> {
        let seq: Option<i64> = on_pool!(self, pool => sqlx::query_scalar(
            "SELECT seq_reserved FROM episodes WHERE id = $1",
        )
        .bind(id)
        .fetch_optional(pool)
        .await?);
        Ok(seq.unwrap_or(0).max(0) as u64)
    }

    /// Records that step numbers below `below` may be issued; committed before the first of them is.
    /// A reservation only ever grows here, whoever else writes the row.
    pub async fn reserve_seqs(&self, id: &str, below: u64) -> Result<(), MemoryError> {
        on_pool!(self, pool => sqlx::query(
            "UPDATE episodes SET seq_reserved = $1 WHERE id = $2 AND seq_reserved < $1",
        )
        .bind(below as i64)
        .bind(id)
        .execute(pool)
        .await
        .map(drop)?);
        Ok(())
    }

    /// At a clean stop of replica `owner`: exactly the numbers below `next` were issued, the
    /// episode's `protections` (JSON, when given) are what its next actor starts from, and its
    /// lease is given up, so any replica may take it over at once. Does nothing (returns false)
    /// when `owner` no longer holds the lease: the replica that took the episode over may have
    /// issued numbers past `next` already.
    pub async fn release_seqs(
        &self,
        id: &str,
        next: u64,
        owner: &str,
        protections: Option<&str>,
    ) -> Result<bool, MemoryError> {
        let done = on_pool!(self, pool => sqlx::query(
            "UPDATE episodes SET seq_reserved = $1, lease_owner = NULL, protections = COALESCE($4, protections)
             WHERE id = $2 AND lease_owner = $3",
        )
        .bind(next as i64)
        .bind(id)
        .bind(owner)
        .bind(protections)
        .execute(pool)
        .await?
        .rows_affected());
        Ok(done == 1)
    }

    /// Replica `id` is alive until `expires_at_ms`; `url` is where it can be reached directly, and
    /// `secret_sha256` (kept once given) the digest of the secret it asks other replicas with.
    pub async fn renew_replica(
        &self,
        id: &str,
        url: Option<&str>,
        expires_at_ms: i64,
        secret_sha256: Option<&str>,
    ) -> Result<(), MemoryError> {
        on_pool!(self, pool => sqlx::query(
            "INSERT INTO replicas (id, url, expires_at_ms, secret_sha256) VALUES ($1, $2, $3, $4)
             ON CONFLICT (id) DO UPDATE SET url = excluded.url, expires_at_ms = excluded.expires_at_ms,
                 secret_sha256 = COALESCE(excluded.secret_sha256, replicas.secret_sha256)",
        )
        .bind(id)
        .bind(url)
        .bind(expires_at_ms)
        .bind(secret_sha256)
        .execute(pool)
        .await
        .map(drop)?);
        Ok(())
    }

    /// The secret digest of replica `id` while its row is alive at `now_ms`: how a release request
    /// from another replica is told from a client's.
    pub async fn replica_secret(&self, id: &str, now_ms: i64) -> Result<Option<String>, MemoryError> {
        let secret: Option<Option<String>> = on_pool!(self, pool => sqlx::query_scalar(
            "SELECT secret_sha256 FROM replicas WHERE id = $1 AND expires_at_ms > $2",
        )
        .bind(id)
        .bind(now_ms)
        .fetch_optional(pool)
        .await?);
        Ok(secret.flatten())
    }

    /// Replica `id` stopped cleanly; rows of replicas expired before `cutoff_ms` go with it.
    pub async fn retire_replica(&self, id: &str, cutoff_ms: i64) -> Result<(), MemoryError> {
        on_pool!(self, pool => sqlx::query("DELETE FROM replicas WHERE id = $1 OR expires_at_ms < $2")
            .bind(id)
            .bind(cutoff_ms)
            .execute(pool)
            .await
            .map(drop)?);
        Ok(())
    }

    /// Gives replica `owner` the lease of active episode `id` when nobody else holds it: no owner,
    /// `owner` itself, or an owner whose replica row has expired by `now_ms` (or is gone). One
    /// statement, so of two replicas racing for an episode exactly one wins.
    pub async fn acquire_lease(&self, id: &str, owner: &str, now_ms: i64) -> Result<bool, MemoryError> {
        let done = on_pool!(self, pool => sqlx::query(
            "UPDATE episodes SET lease_owner = $1
             WHERE id = $2 AND status = 'active'
               AND (lease_owner IS NULL OR lease_owner = $1
                    OR NOT EXISTS (SELECT 1 FROM replicas r
                                   WHERE r.id = episodes.lease_owner AND r.expires_at_ms > $3))",
        )
        .bind(owner)
        .bind(id)
        .bind(now_ms)
        .execute(pool)
        .await?
        .rows_affected());
        Ok(done == 1)
    }

    /// Who holds episode `id`'s lease, when anyone does and their replica row is still there.
    pub async fn lease_holder(&self, id: &str) -> Result<Option<LeaseHolder>, MemoryError> {
        let row = on_pool!(self, pool => sqlx::query_as::<_, (String, Option<String>, i64)>(
            "SELECT r.id, r.url, r.expires_at_ms FROM episodes e JOIN replicas r ON r.id = e.lease_owner
             WHERE e.id = $1",
        )
        .bind(id)
        .fetch_optional(pool)
        .await?);
        Ok(row.map(|(replica, url, expires_at_ms)| LeaseHolder { replica, url, expires_at_ms }))
    }

    /// The active episodes whose lease replica `owner` holds.
    pub async fn leased_by(&self, owner: &str) -> Result<Vec<String>, MemoryError> {
        Ok(on_pool!(self, pool => sqlx::query_scalar(
            "SELECT id FROM episodes WHERE lease_owner = $1 AND status = 'active'",
        )
        .bind(owner)
        .fetch_all(pool)
        .await?))
    }

    /// The time of an episode's last stored step (the observation it answered).
    pub async fn last_step_t(&self, id: &str) -> Result<Option<f64>, MemoryError> {
        Ok(on_pool!(self, pool => sqlx::query_scalar(
            "SELECT t FROM steps WHERE episode_id = $1 ORDER BY seq DESC LIMIT 1",
        )
        .bind(id)
        .fetch_optional(pool)
        .await?))
    }

    /// The highest stored step number of an episode.
    pub async fn last_seq(&self, id: &str) -> Result<Option<u64>, MemoryError> {
        let seq: Option<i64> = on_pool!(self, pool => sqlx::query_scalar(
            "SELECT MAX(seq) FROM steps WHERE episode_id = $1",
        )
        .bind(id)
        .fetch_one(pool)
        .await?);
        Ok(seq.map(|s| s as u64))
    }

    /// Writes a batch of steps in one transaction, in multi-row statements of `STEP_CHUNKS` rows
    /// (one round trip to the driver per statement, not per step).
    pub(crate) async fn insert_steps(&self, steps: &[StepRecord]) -> Result<(), MemoryError> {
        on_pool!(self, pool => {
            let mut tx = pool.begin().await?;
            let mut rest = steps;
            while !rest.is_empty() {
                let rows = STEP_CHUNKS.iter().copied().find(|&c| c <= rest.len()).unwrap_or(1);
                let (chunk, tail) = rest.split_at(rows);
                let mut query = sqlx::query(steps_insert_sql(pool, rows));
                for s in chunk {
                    let [rl_vx, rl_vy] = split(s.sources.rl);
                    let [lm_vx, lm_vy] = split(s.sources.lm);
                    let [w_rl, w_lm] = split(s.sources.weights);
                    query = query
                        .bind(&*s.episode_id)
                        .bind(s.seq as i64)
                        .bind(s.t)
                        .bind(&s.observation_json)
                        .bind(i64::from(s.guidance_version))
                        .bind(rl_vx)
                        .bind(rl_vy)
                        .bind(lm_vx)
                        .bind(lm_vy)
                        .bind(w_rl)
                        .bind(w_lm)
                        .bind(s.sources.lm_age_s)
                        .bind(s.vx)
                        .bind(s.vy)
                        .bind(s.twist.linear_x)
                        .bind(s.twist.linear_y)
                        .bind(s.twist.angular_z)
                        .bind(s.safety.as_str())
                        .bind(s.latency_us as i64)
                        .bind(s.created_at_ms);
                }
                query.execute(&mut *tx).await?;
                rest = tail;
            }
            tx.commit().await?;
        });
        Ok(())
    }

    pub(crate) async fn insert_llm_calls(&self, calls: &[LlmCallRecord]) -> Result<(), MemoryError> {
        on_pool!(self, pool => {
            let mut tx = pool.begin().await?;
            for c in calls {
                sqlx::query(
                    "INSERT INTO llm_calls (role, model, started_at_ms, latency_ms, attempts, prompt_tokens,
                        completion_tokens, outcome, error, prompt_sha256)
                     VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10)",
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
        });
        Ok(())
    }

    /// Stores demonstrations in one transaction.
    pub async fn insert_demonstrations(&self, demos: &[demos::Demonstration]) -> Result<(), MemoryError> {
        let now = now_ms();
        on_pool!(self, pool => {
            let mut tx = pool.begin().await?;
            for d in demos {
                let s = &d.situation;
                sqlx::query(
                    // `lateral` is quoted: a reserved word in PostgreSQL.
                    "INSERT INTO demonstrations (method, task, seed, step, target_distance, nearest_gap, \
                     nearest_bearing, social_distance, max_speed, norm, forward, \"lateral\", created_at_ms) \
                     VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13)",
                )
                .bind(d.method.name())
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
        });
        Ok(())
    }

    /// Up to `limit` demonstrations, oldest first.
    pub async fn demonstrations(&self, limit: u32) -> Result<Vec<demos::Demonstration>, MemoryError> {
        let rows = on_pool!(self, pool => sqlx::query_as::<_, records::RawDemonstration>(
            "SELECT * FROM demonstrations ORDER BY id LIMIT $1",
        )
        .bind(i64::from(limit))
        .fetch_all(pool)
        .await?);
        rows.into_iter().map(demos::Demonstration::try_from).collect()
    }

    /// The stored LLM call records started at or after `since_ms`, oldest first (`salm calls`).
    pub async fn llm_calls_since(&self, since_ms: i64) -> Result<Vec<LlmCallRow>, MemoryError> {
        Ok(on_pool!(self, pool => sqlx::query_as::<_, LlmCallRow>(
            "SELECT role, model, started_at_ms, latency_ms, attempts, prompt_tokens, completion_tokens,
                outcome, error
             FROM llm_calls WHERE started_at_ms >= $1 ORDER BY started_at_ms, id",
        )
        .bind(since_ms)
        .fetch_all(pool)
        .await?))
    }

    /// How many LLM calls are stored (for tests and `/readyz`-style checks).
    pub async fn llm_call_count(&self) -> Result<u64, MemoryError> {
        let n: i64 = on_pool!(self, pool => sqlx::query_scalar("SELECT COUNT(*) FROM llm_calls")
            .fetch_one(pool)
            .await?);
        Ok(n as u64)
    }

    /// Retention: deletes every episode that ended before `cutoff_ms`, with its steps, feedback and
    /// guidance versions, and the LLM call records started before it; active episodes are never
    /// touched. Returns how many episodes went. The freed space is reused by later writes (an SQLite
    /// file does not shrink; `VACUUM` on a stopped server returns it to the disk; PostgreSQL's
    /// autovacuum reclaims its own).
    pub async fn delete_ended_before(&self, cutoff_ms: i64) -> Result<u64, MemoryError> {
        let old = "SELECT id FROM episodes WHERE status = 'ended' AND ended_at_ms < $1";
        let gone = on_pool!(self, pool => {
            let mut tx = pool.begin().await?;
            for table in ["steps", "guidance_versions", "feedback"] {
                sqlx::query(&format!("DELETE FROM {table} WHERE episode_id IN ({old})"))
                    .bind(cutoff_ms)
                    .execute(&mut *tx)
                    .await?;
            }
            let gone = sqlx::query("DELETE FROM episodes WHERE status = 'ended' AND ended_at_ms < $1")
                .bind(cutoff_ms)
                .execute(&mut *tx)
                .await?
                .rows_affected();
            sqlx::query("DELETE FROM llm_calls WHERE started_at_ms < $1")
                .bind(cutoff_ms)
                .execute(&mut *tx)
                .await?;
            tx.commit().await?;
            gone
        });
        if let Pool::Sqlite(pool) = &self.pool {
            // Keeps the WAL from growing with the deletions; the planner's statistics stay current.
            sqlx::query("PRAGMA wal_checkpoint(PASSIVE)").execute(pool).await?;
            sqlx::query("PRAGMA optimize").execute(pool).await?;
        }
        Ok(gone)
    }

    /// A trivial query: the database answers.
    pub async fn ping(&self) -> Result<(), MemoryError> {
        on_pool!(self, pool => sqlx::query("SELECT 1").execute(pool).await.map(drop)?);
        Ok(())
    }

    /// Closes every connection; on SQLite, checkpoints the WAL into the main file first.
    pub async fn close(&self) {
        match &self.pool {
            Pool::Sqlite(pool) => {
                if let Err(e) = sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)").execute(pool).await {
                    tracing::warn!(error = %e, "WAL checkpoint at close failed");
                }
                pool.close().await;
            }
            Pool::Postgres(pool) => pool.close().await,
        }
    }
}

/// The statement that stores one guidance version, for either backend's transaction.
fn insert_guidance<'q, DB>(
    episode_id: &'q str,
    g: &Guidance,
    feedback_id: Option<i64>,
    at_ms: i64,
) -> sqlx::query::Query<'q, DB, DB::Arguments<'q>>
where
    DB: sqlx::Database,
    &'q str: sqlx::Encode<'q, DB> + sqlx::Type<DB>,
    String: sqlx::Encode<'q, DB> + sqlx::Type<DB>,
    i64: sqlx::Encode<'q, DB> + sqlx::Type<DB>,
    Option<i64>: sqlx::Encode<'q, DB> + sqlx::Type<DB>,
{
    sqlx::query(
        "INSERT INTO guidance_versions (episode_id, version, guidance, feedback_id, created_at_ms)
         VALUES ($1, $2, $3, $4, $5)",
    )
    .bind(episode_id)
    .bind(i64::from(g.version))
    .bind(json(g))
    .bind(feedback_id)
    .bind(at_ms)
}

fn json<T: serde::Serialize + ?Sized>(v: &T) -> String {
    // Serialising our own plain data types cannot fail (no maps with non-string keys, no I/O).
    serde_json::to_string(v).unwrap_or_else(|_| "null".to_string())
}

/// The sizes of the steps' multi-row INSERT, largest first: a batch is cut into statements of these
/// sizes, so each connection prepares and caches four step statements, whatever the batch.
const STEP_CHUNKS: [usize; 4] = [64, 16, 4, 1];

/// The steps INSERT for `rows` rows (one of `STEP_CHUNKS`) on the backend of `pool`, made once from
/// placeholders only. DO NOTHING: a step re-sent after a writer retry must not fail the whole batch.
/// SQLite's placeholders are anonymous (`?`): SQLite finds a numbered one's name by walking a list,
/// which the driver does for every parameter, so a statement of 1,280 `$n` would bind in quadratic
/// time.
fn steps_insert_sql<DB: sqlx::Database>(_pool: &sqlx::Pool<DB>, rows: usize) -> &'static str {
    const COLUMNS: usize = 20;
    static SQLITE: std::sync::OnceLock<Vec<String>> = std::sync::OnceLock::new();
    static POSTGRES: std::sync::OnceLock<Vec<String>> = std::sync::OnceLock::new();
    let numbered = DB::NAME != <sqlx::Sqlite as sqlx::Database>::NAME;
    let all = if numbered { &POSTGRES } else { &SQLITE }.get_or_init(|| {
        STEP_CHUNKS
            .iter()
            .map(|&n| {
                let values: Vec<String> = (0..n)
                    .map(|r| {
                        let row: Vec<String> = (1..=COLUMNS)
                            .map(|c| if numbered { format!("${}", r * COLUMNS + c) } else { "?".to_string() })
                            .collect();
                        format!("({})", row.join(", "))
                    })
                    .collect();
                format!(
                    "INSERT INTO steps (episode_id, seq, t, observation, guidance_version, rl_vx, rl_vy, \
                     lm_vx, lm_vy, w_rl, w_lm, lm_age_s, vx, vy, linear_x, linear_y, angular_z, safety, \
                     latency_us, created_at_ms) VALUES {} ON CONFLICT DO NOTHING",
                    values.join(", ")
                )
            })
            .collect()
    });
    let i = STEP_CHUNKS.iter().position(|&c| c == rows).expect("a size of STEP_CHUNKS");
    &all[i]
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

    // The store's behaviour on both backends is pinned by tests/it/store.rs; what is SQLite's alone
    // (the file on disk) is pinned here.
    #[cfg(unix)]
    #[tokio::test]
    async fn a_new_database_file_is_private_to_its_owner() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.db");
        let store = Store::connect(&DbLocation::Sqlite(path.clone())).await.unwrap();
        assert_eq!(store.backend(), "sqlite");
        store.close().await;
        let mode = std::fs::metadata(&path).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o600, "{mode:o}");
    }

    /// Steps stored in the WITHOUT ROWID table of versions 1 to 7 come through the move to the rowid
    /// table whole and in order, and the moved table keeps the (episode, seq) key: a step stored
    /// twice is kept once.
    #[tokio::test]
    async fn steps_stored_before_the_rowid_table_keep_their_order_and_their_key() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v7.db");
        let options = SqliteConnectOptions::new().filename(&path).create_if_missing(true);
        let pool = SqlitePoolOptions::new().max_connections(1).connect_with(options).await.unwrap();
        let before = migrations::Embedded(&migrations::SQLITE.0[..7]);
        before.migrator().await.unwrap().run(&pool).await.unwrap();
        sqlx::query(
            "INSERT INTO episodes (id, token_sha256, task, method, mode, llm, landmarks, status, created_at_ms)
             VALUES ('e1', 'x', 'p2p', 'salm', 'realtime', 'offline', '{}', 'active', 0)",
        )
        .execute(&pool)
        .await
        .unwrap();
        for seq in [2i64, 0, 1] {
            sqlx::query(
                "INSERT INTO steps (episode_id, seq, t, observation, guidance_version, vx, vy, safety,
                    latency_us, created_at_ms) VALUES ('e1', $1, $2, $3, 1, 0.5, 0.0, 'none', 10, 0)",
            )
            .bind(seq)
            .bind(seq as f64 * 0.25)
            .bind(r#"{"t":0.0,"robot":{"px":0,"py":0,"vx":0,"vy":0,"radius":0.3},"humans":[]}"#)
            .execute(&pool)
            .await
            .unwrap();
        }
        pool.close().await;

        let store = Store::open(&path).await.unwrap();
        let Pool::Sqlite(pool) = &store.pool else { unreachable!("an SQLite store") };
        let steps = store.steps("e1", None, 10).await.unwrap();
        assert_eq!(steps.iter().map(|s| s.seq).collect::<Vec<_>>(), [0, 1, 2]);
        assert_eq!(steps[2].t, 0.5);
        let rowid: (i64,) =
            sqlx::query_as("SELECT rowid FROM steps WHERE seq = 2").fetch_one(pool).await.unwrap();
        assert!(rowid.0 > 0, "a rowid table");
        let again = sqlx::query(
            "INSERT INTO steps (episode_id, seq, t, observation, guidance_version, vx, vy, safety,
                latency_us, created_at_ms) VALUES ('e1', 2, 9.0, '{}', 1, 0.5, 0.0, 'none', 10, 0)
             ON CONFLICT DO NOTHING",
        )
        .execute(pool)
        .await
        .unwrap();
        assert_eq!(again.rows_affected(), 0, "the key is kept");
        store.close().await;
    }
}
