//! Where the memory lives, as the `db` setting names it: an SQLite file (the embedded default) or a
//! PostgreSQL server. This file only parses and prints the address; `Store::connect` opens it.
//! A PostgreSQL URL may hold a password, so the address never prints one (`Display` and `Debug`
//! alike show `***`).

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

/// The `db` setting: a `postgres://` or `postgresql://` URL selects PostgreSQL; `sqlite://PATH`,
/// `sqlite:PATH` or a plain path selects an SQLite file.
#[derive(Clone, PartialEq, Eq)]
pub enum DbLocation {
    Sqlite(PathBuf),
    /// A libpq-style URL: `postgres://user:password@host:port/database?sslmode=require`.
    Postgres(String),
}

impl DbLocation {
    pub fn backend(&self) -> &'static str {
        match self {
            DbLocation::Sqlite(_) => "sqlite",
            DbLocation::Postgres(_) => "postgres",
        }
    }
}

impl FromStr for DbLocation {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let text = text.trim();
        if text.is_empty() {
            return Err("is empty: name an SQLite file or a postgres:// URL".into());
        }
        if text.starts_with("postgres://") || text.starts_with("postgresql://") {
            // The driver's own parser, so that what is accepted here is what it can open.
            sqlx::postgres::PgConnectOptions::from_str(text)
                .map_err(|e| format!("`{}` is not a PostgreSQL URL: {e}", redacted(text)))?;
            return Ok(DbLocation::Postgres(text.to_string()));
        }
        if let Some(path) = text.strip_prefix("sqlite://").or_else(|| text.strip_prefix("sqlite:")) {
            if path.contains('?') {
                return Err(format!(
                    "`{text}`: SQLite URL options are not supported (the server sets WAL and its pragmas itself)"
                ));
            }
            if path.is_empty() {
                return Err(format!("`{text}` names no file"));
            }
            return Ok(DbLocation::Sqlite(PathBuf::from(path)));
        }
        if let Some((scheme, _)) = text.split_once("://") {
            return Err(format!(
                "unsupported database `{scheme}://`: use a postgres:// URL or an SQLite file path"
            ));
        }
        Ok(DbLocation::Sqlite(PathBuf::from(text)))
    }
}

impl<'de> serde::Deserialize<'de> for DbLocation {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        text.parse().map_err(serde::de::Error::custom)
    }
}

impl fmt::Display for DbLocation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DbLocation::Sqlite(path) => write!(f, "{}", path.display()),
            DbLocation::Postgres(url) => f.write_str(&redacted(url)),
        }
    }
}

impl fmt::Debug for DbLocation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}({self})", self.backend())
    }
}

/// `url` with every password it holds replaced by `***`: the one in its user part
/// (`user:password@`) and a `password=` query parameter (libpq's and the driver's alike).
fn redacted(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else { return url.to_string() };
    let (before_query, query) = match rest.split_once('?') {
        Some((before, query)) => (before, Some(query)),
        None => (rest, None),
    };
    // The user part ends at the last `@` before the query, so a `/` in the password is masked too.
    let mut out = format!("{scheme}://");
    match before_query.rsplit_once('@') {
        Some((user_info, host)) => {
            match user_info.split_once(':') {
                Some((user, _password)) => out.push_str(&format!("{user}:***")),
                None => out.push_str(user_info),
            }
            out.push('@');
            out.push_str(host);
        }
        None => out.push_str(before_query),
    }
    if let Some(query) = query {
        let params: Vec<String> = query
            .split('&')
            .map(|param| match param.split_once('=') {
                Some((key, _)) if key.eq_ignore_ascii_case("password") => format!("{key}=***"),
                _ => param.to_string(),
            })
            .collect();
        out.push('?');
        out.push_str(&params.join("&"));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_path_or_an_sqlite_url_is_a_file_and_a_postgres_url_a_server() {
        assert_eq!("salm.db".parse(), Ok(DbLocation::Sqlite("salm.db".into())));
        assert_eq!("sqlite:///var/lib/salm.db".parse(), Ok(DbLocation::Sqlite("/var/lib/salm.db".into())));
        assert_eq!("sqlite:data/salm.db".parse(), Ok(DbLocation::Sqlite("data/salm.db".into())));
        let url = "postgres://salm:pw@db.local:5432/salm?sslmode=require";
        assert_eq!(url.parse(), Ok(DbLocation::Postgres(url.into())));
        assert!(matches!("postgresql://localhost/salm".parse(), Ok(DbLocation::Postgres(_))));
    }

    #[test]
    fn a_malformed_or_unsupported_location_is_refused_with_the_reason() {
        for (text, says) in [
            ("", "empty"),
            ("mysql://localhost/salm", "unsupported database `mysql://`"),
            ("postgres://localhost:notaport/salm", "not a PostgreSQL URL"),
            ("sqlite://salm.db?mode=memory", "options are not supported"),
            ("sqlite://", "names no file"),
        ] {
            let err = text.parse::<DbLocation>().unwrap_err();
            assert!(err.contains(says), "{text}: {err}");
        }
    }

    #[test]
    fn a_postgres_password_never_prints() {
        let db: DbLocation = "postgres://salm:hunter2@db.local/salm".parse().unwrap();
        assert_eq!(db.to_string(), "postgres://salm:***@db.local/salm");
        assert!(!format!("{db:?}").contains("hunter2"));
        let err = "postgres://salm:hunter2@db.local:x/salm".parse::<DbLocation>().unwrap_err();
        assert!(!err.contains("hunter2"), "{err}");
        let plain: DbLocation = "postgres://salm@db.local/salm".parse().unwrap();
        assert_eq!(plain.to_string(), "postgres://salm@db.local/salm");
    }

    #[test]
    fn a_password_given_as_a_query_parameter_never_prints_either() {
        let db: DbLocation = "postgres://u@h/db?sslmode=require&password=secret".parse().unwrap();
        assert_eq!(db.to_string(), "postgres://u@h/db?sslmode=require&password=***");
        assert!(!format!("{db:?}").contains("secret"));
        let db: DbLocation = "postgresql://u@h/db?password=secret".parse().unwrap();
        assert_eq!(db.to_string(), "postgresql://u@h/db?password=***");
        let err = "postgres://u@h:x/db?password=secret".parse::<DbLocation>().unwrap_err();
        assert!(!err.contains("secret"), "{err}");
        // A `/` in the user part's password does not end the user part early.
        let db = DbLocation::Postgres("postgres://u:se/cret@h/db".into());
        assert_eq!(db.to_string(), "postgres://u:***@h/db");
    }
}
