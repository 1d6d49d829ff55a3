//! The `--data` grammar, parsed once: a phasebench dataset (a directory, or a published
//! dataset's URL that the command fetches and verifies) or a LeRobot dataset directory
//! (`lerobot:DIR`). `Display` prints it back as it parses (`parse(display(s)) == s`).

use std::path::PathBuf;

/// What `--data` names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DataSource {
    /// A phasebench dataset directory or URL.
    Phasebench(String),
    /// A LeRobot dataset directory (`lerobot:DIR`).
    LeRobot(PathBuf),
}

/// A `--data` that names nothing.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("--data {given:?}: {message}")]
pub struct DataSourceError {
    /// The argument as given.
    pub given: String,
    /// What is wrong.
    pub message: &'static str,
}

impl std::str::FromStr for DataSource {
    type Err = DataSourceError;

    fn from_str(s: &str) -> Result<Self, DataSourceError> {
        let bad = |message| DataSourceError {
            given: s.to_string(),
            message,
        };
        match s.strip_prefix("lerobot:") {
            Some("") => Err(bad("lerobot:DIR names a LeRobot dataset directory")),
            Some(dir) => Ok(Self::LeRobot(PathBuf::from(dir))),
            None if s.is_empty() => Err(bad("expected DIR, URL or lerobot:DIR")),
            None => Ok(Self::Phasebench(s.to_string())),
        }
    }
}

impl std::fmt::Display for DataSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Phasebench(s) => f.write_str(s),
            Self::LeRobot(dir) => write!(f, "lerobot:{}", dir.display()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_form_round_trips_and_an_empty_one_is_refused() {
        for given in [
            "data/counting-96-v3",
            "https://host/datasets/counting@v1",
            "lerobot:/data/so100-pick",
            "lerobot:relative/dir",
        ] {
            let source: DataSource = given.parse().unwrap();
            assert_eq!(source.to_string(), given);
        }
        assert_eq!(
            "lerobot:d".parse::<DataSource>().unwrap(),
            DataSource::LeRobot("d".into())
        );
        for bad in ["", "lerobot:"] {
            let e = bad.parse::<DataSource>().unwrap_err().to_string();
            assert!(e.contains(&format!("{bad:?}")), "{e}");
        }
    }
}
