//! The migrations of `migrations/<backend>/`, embedded in the binary and read the way sqlx reads
//! a migrations folder (`<version>_<description>.sql`, a simple migration each, checksummed by
//! `sqlx::migrate::Migration::new`), so a database migrated by any earlier build verifies. Listed
//! by hand rather than through sqlx's `migrate!` macro: its procedural macros compile a second copy
//! of both database drivers into every build. A test keeps each list equal to its folder.

use std::borrow::Cow;

use futures_util::future::BoxFuture;
use sqlx::error::BoxDynError;
use sqlx::migrate::{Migration, MigrationSource, MigrationType, Migrator};

/// A backend's migrations: each file's name and text.
#[derive(Debug, Clone, Copy)]
pub struct Embedded(pub &'static [(&'static str, &'static str)]);

macro_rules! embed {
    ($dir:literal: $($file:literal),* $(,)?) => {
        Embedded(&[$(($file, include_str!(concat!("../../migrations/", $dir, "/", $file)))),*])
    };
}

pub const SQLITE: Embedded = embed!("sqlite": "0001_memory.sql", "0002_demonstrations.sql", "0003_seq_reservations.sql", "0004_leases.sql", "0005_handover.sql", "0006_kinematics.sql", "0007_step_twists.sql", "0008_steps_appended.sql");
pub const POSTGRES: Embedded = embed!("postgres": "0001_memory.sql", "0002_demonstrations.sql", "0003_seq_reservations.sql", "0004_leases.sql", "0005_handover.sql", "0006_kinematics.sql", "0007_step_twists.sql", "0008_steps_appended.sql");

impl Embedded {
    /// The migrations, as sqlx would resolve them from the folder.
    pub fn migrations(self) -> Result<Vec<Migration>, String> {
        self.0.iter().map(|(file, sql)| migration(file, sql)).collect()
    }

    /// A migrator over these migrations.
    pub async fn migrator(self) -> Result<Migrator, sqlx::migrate::MigrateError> {
        Migrator::new(self).await
    }
}

/// One file as sqlx reads it: the version before the first `_`, the rest of the name with `_` as
/// spaces for the description, no transaction when the text starts with `-- no-transaction`.
fn migration(file: &str, sql: &'static str) -> Result<Migration, String> {
    let stem = file.strip_suffix(".sql").ok_or_else(|| format!("migration `{file}` is not a .sql file"))?;
    let (version, description) = stem
        .split_once('_')
        .ok_or_else(|| format!("migration `{file}` is not named <version>_<description>.sql"))?;
    let version: i64 =
        version.parse().map_err(|_| format!("migration `{file}`: `{version}` is not a version"))?;
    let description = Cow::Owned(description.replace('_', " "));
    let no_tx = sql.starts_with("-- no-transaction");
    Ok(Migration::new(version, description, MigrationType::Simple, Cow::Borrowed(sql), no_tx))
}

impl<'s> MigrationSource<'s> for Embedded {
    fn resolve(self) -> BoxFuture<'s, Result<Vec<Migration>, BoxDynError>> {
        Box::pin(async move { self.migrations().map_err(BoxDynError::from) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn files_in(dir: &str) -> Vec<(String, String)> {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("migrations").join(dir);
        let mut files: Vec<(String, String)> = std::fs::read_dir(path)
            .unwrap()
            .map(|e| e.unwrap().path())
            .map(|p| {
                (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read_to_string(&p).unwrap())
            })
            .collect();
        files.sort();
        files
    }

    #[test]
    fn each_list_is_its_folder_in_order() {
        for (dir, embedded) in [("sqlite", SQLITE), ("postgres", POSTGRES)] {
            let listed: Vec<(String, String)> =
                embedded.0.iter().map(|(f, sql)| (f.to_string(), sql.to_string())).collect();
            assert_eq!(listed, files_in(dir), "migrations/{dir} and its embedded list differ");
        }
    }

    #[test]
    fn files_read_as_sqlx_reads_a_folder() {
        let migrations = SQLITE.migrations().unwrap();
        assert_eq!(migrations.iter().map(|m| m.version).collect::<Vec<_>>(), [1, 2, 3, 4, 5, 6, 7, 8]);
        assert_eq!(migrations[2].description, "seq reservations");
        assert_eq!(migrations[0].migration_type, MigrationType::Simple);
        assert!(!migrations[0].no_tx);
        // sqlx checksums the text with SHA-384, as its macro did for the databases already migrated.
        assert_eq!(migrations[0].checksum.len(), 48);
        let bad = migration("first.sql", "");
        assert!(bad.unwrap_err().contains("<version>_<description>"));
    }
}
