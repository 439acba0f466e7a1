//! Where the database is: a SQLite file or a PostgreSQL server, from the server's `db` setting.

use std::fmt;
use std::path::{Path, PathBuf};

/// The database engine behind a [`super::Store`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Engine {
    /// An embedded SQLite file: one server per file.
    Sqlite,
    /// A PostgreSQL server: any number of Asterism servers on one database.
    Postgres,
}

/// A parsed `db` setting.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Location {
    /// A SQLite file (a plain path or `sqlite://PATH`).
    Sqlite(PathBuf),
    /// A `postgres://` or `postgresql://` URL (user, password, host, port, database, options).
    Postgres(String),
}

impl Location {
    /// Reads `db`: `postgres://…` and `postgresql://…` are PostgreSQL, `sqlite://PATH` and any
    /// other path a SQLite file. Errors name what is wrong (an empty path, another URL scheme,
    /// a PostgreSQL URL without a host).
    pub fn parse(db: &Path) -> anyhow::Result<Self> {
        let text = db.to_string_lossy();
        if let Some(rest) = ["postgres://", "postgresql://"]
            .iter()
            .find_map(|p| text.strip_prefix(p))
        {
            let host = rest.rsplit_once('@').map_or(rest, |(_, h)| h);
            anyhow::ensure!(
                !host.is_empty() && !host.starts_with('/') && !host.starts_with('?'),
                "db: a PostgreSQL URL needs a host: postgres://USER:PASSWORD@HOST:PORT/DATABASE"
            );
            return Ok(Self::Postgres(text.into_owned()));
        }
        let path = text.strip_prefix("sqlite://").unwrap_or(&text);
        anyhow::ensure!(!path.is_empty(), "db: empty database path");
        if let Some((scheme, _)) = path.split_once("://") {
            anyhow::bail!(
                "db: `{scheme}://` is not a database this server speaks (a SQLite path, \
                 sqlite://PATH or postgres://…)"
            );
        }
        Ok(Self::Sqlite(PathBuf::from(path)))
    }
}

/// The location for logs and errors: a PostgreSQL URL's password is shown as `***`.
impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Sqlite(path) => write!(f, "{}", path.display()),
            Self::Postgres(url) => f.write_str(&redact(url)),
        }
    }
}

/// `url` with the password of its user-info part replaced by `***`.
fn redact(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_owned();
    };
    let (authority, tail) = rest.split_at(rest.find(['/', '?']).unwrap_or(rest.len()));
    match authority.rsplit_once('@') {
        Some((userinfo, host)) => match userinfo.split_once(':') {
            Some((user, _)) => format!("{scheme}://{user}:***@{host}{tail}"),
            None => url.to_owned(),
        },
        None => url.to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_and_urls_name_their_engine() {
        let sqlite = Location::parse(Path::new("data/asterism.db")).unwrap();
        assert_eq!(sqlite, Location::Sqlite("data/asterism.db".into()));
        let url = Location::parse(Path::new("sqlite:///var/lib/a.db")).unwrap();
        assert_eq!(url, Location::Sqlite("/var/lib/a.db".into()));
        let pg = Location::parse(Path::new("postgres://u:p@db:5432/fleet")).unwrap();
        assert!(matches!(pg, Location::Postgres(_)));
        let pg = Location::parse(Path::new("postgresql://db/fleet")).unwrap();
        assert_eq!(pg, Location::Postgres("postgresql://db/fleet".into()));
    }

    #[test]
    fn bad_settings_are_refused_naming_db() {
        for bad in [
            "",
            "sqlite://",
            "mysql://db/x",
            "postgres://",
            "postgres://u@/x",
        ] {
            let e = Location::parse(Path::new(bad)).unwrap_err().to_string();
            assert!(e.starts_with("db: "), "{bad}: {e}");
        }
    }

    #[test]
    fn the_password_never_shows() {
        let pg = Location::parse(Path::new(
            "postgres://fleet:s3cret@db:5432/a?sslmode=require",
        ));
        assert_eq!(
            pg.unwrap().to_string(),
            "postgres://fleet:***@db:5432/a?sslmode=require"
        );
        let no_password = Location::parse(Path::new("postgres://fleet@db/a")).unwrap();
        assert_eq!(no_password.to_string(), "postgres://fleet@db/a");
    }
}
