//! The `--embedder` grammar, parsed once: [`EmbedderSpec`] parses a spec (`FromStr`), prints
//! it back in its canonical form (`Display`: `parse(display(s)) == s` for every spec), and
//! resolves a published run (`tcn:URL[@REVISION]`) to the local directory a fetch put it in
//! ([`EmbedderSpec::resolve`]). Every command, the benchmark harness, the verifier, the
//! leaderboard and the site take embedders apart through it and nothing else.

use std::path::PathBuf;

use phasebench_train::model::ModelConfig;
use phasebench_train::run_layout::Which;
use serde::{Deserialize, Serialize};

use super::api::{EmbedError, Embedder};
use super::builtin::{Oracle, Pixels};

/// Which embedder, parsed from `--embedder`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum EmbedderSpec {
    /// A trained TCN run.
    Tcn {
        /// The run directory.
        run: PathBuf,
        /// Best (default) or latest checkpoint.
        latest: bool,
    },
    /// Downsampled raw pixels.
    Pixels {
        /// Side of the downsampled image.
        side: u32,
    },
    /// The paper's network, untrained.
    RandomInit {
        /// Initialization seed.
        seed: u64,
    },
    /// A program speaking the Arrow IPC protocol of [`crate::external`].
    External {
        /// The command line (run with `sh -c`).
        command: String,
    },
    /// The ground-truth count.
    Oracle,
}

impl EmbedderSpec {
    /// Whether it reads the world's ground truth rather than the image alone (`oracle`):
    /// results mark it.
    pub fn uses_ground_truth(&self) -> bool {
        matches!(self, Self::Oracle)
    }

    /// The embedding width of a built-in embedder (`oracle` 1, `pixels:N` 3N², `random-init`
    /// the paper network's), what any result row naming it must record; `None` for trained
    /// and external embedders, whose width is their own.
    pub fn builtin_dim(&self) -> Option<usize> {
        match self {
            Self::Oracle => Some(Oracle.dim()),
            Self::Pixels { side } => Some(Pixels { side: *side }.dim()),
            Self::RandomInit { .. } => Some(ModelConfig::paper().embedding),
            Self::Tcn { .. } | Self::External { .. } => None,
        }
    }
}

impl std::str::FromStr for EmbedderSpec {
    type Err = EmbedError;

    fn from_str(spec: &str) -> Result<Self, EmbedError> {
        let bad = |message: &str| EmbedError::Spec {
            spec: spec.to_string(),
            message: message.to_string(),
        };
        let (kind, arg) = match spec.split_once(':') {
            Some((k, a)) => (k, Some(a)),
            None => (spec, None),
        };
        match (kind, arg) {
            ("oracle", None) => Ok(Self::Oracle),
            ("oracle", Some(_)) => Err(bad("oracle takes no argument")),
            ("pixels", None) => Ok(Self::Pixels { side: 16 }),
            ("pixels", Some(a)) => match a.parse::<u32>() {
                Ok(side @ 1..=256) => Ok(Self::Pixels { side }),
                _ => Err(bad("pixels:N takes a side of 1 to 256")),
            },
            ("random-init", None) => Ok(Self::RandomInit { seed: 0 }),
            ("random-init", Some(a)) => a
                .parse()
                .map(|seed| Self::RandomInit { seed })
                .map_err(|_| bad("random-init:SEED takes an unsigned integer")),
            ("tcn", Some(run)) if !run.is_empty() => {
                let (run, latest) = match run.strip_suffix("@latest") {
                    Some(r) => (r, true),
                    None => (run.strip_suffix("@best").unwrap_or(run), false),
                };
                Ok(Self::Tcn {
                    run: PathBuf::from(run),
                    latest,
                })
            }
            ("tcn", _) => Err(bad("tcn:RUN names a run directory")),
            ("external", Some(command)) if !command.trim().is_empty() => Ok(Self::External {
                command: command.to_string(),
            }),
            ("external", _) => Err(bad("external:CMD names a command")),
            _ => Err(bad(
                "expected tcn:RUN[@best|@latest], pixels[:N], random-init[:SEED], external:CMD \
                 or oracle",
            )),
        }
    }
}

/// The canonical form: defaults left out (`pixels`, `random-init`, `tcn:RUN` for the best
/// checkpoint), so that two spellings of one embedder print alike.
impl std::fmt::Display for EmbedderSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Tcn { run, latest } => {
                write!(
                    f,
                    "tcn:{}{}",
                    run.display(),
                    if *latest { "@latest" } else { "" }
                )
            }
            Self::Pixels { side: 16 } => f.write_str("pixels"),
            Self::Pixels { side } => write!(f, "pixels:{side}"),
            Self::RandomInit { seed: 0 } => f.write_str("random-init"),
            Self::RandomInit { seed } => write!(f, "random-init:{seed}"),
            Self::External { command } => write!(f, "external:{command}"),
            Self::Oracle => f.write_str("oracle"),
        }
    }
}

impl EmbedderSpec {
    /// The checkpoint a trained embedder loads (`None` for the others).
    pub fn which(&self) -> Option<Which> {
        match self {
            Self::Tcn { latest, .. } => Some(if *latest { Which::Latest } else { Which::Best }),
            _ => None,
        }
    }

    /// The published run a `tcn:URL[@REVISION]` spec names (`URL[@REVISION]`), which must be
    /// fetched before it loads; `None` for a local run and every other embedder.
    pub fn remote_run(&self) -> Option<&str> {
        match self {
            Self::Tcn { run, .. } => run.to_str().filter(|r| r.contains("://")),
            _ => None,
        }
    }

    /// The spec to load: a published run fetched by `fetch` (given `URL[@REVISION]`, returning
    /// the verified local copy) and named by that directory; every other spec as it is.
    /// `fetch` is the caller's, so that code which must never reach the network (a spot
    /// re-run of an untrusted file) never resolves.
    pub fn resolve<E>(self, fetch: impl FnOnce(&str) -> Result<PathBuf, E>) -> Result<Self, E> {
        match (self.remote_run(), &self) {
            (Some(url), Self::Tcn { latest, .. }) => Ok(Self::Tcn {
                run: fetch(url)?,
                latest: *latest,
            }),
            _ => Ok(self),
        }
    }

    /// A short name for tables and figures: a run's last path component (a URL's without its
    /// revision), an external command's last path component, the canonical spec of the
    /// built-in ones. Unescaped: callers showing it escape it.
    pub fn label(&self) -> String {
        match self {
            Self::Tcn { run, .. } => {
                let run = run.to_string_lossy();
                let run = run.trim_end_matches('/');
                let last = run.rsplit('/').next().unwrap_or(run);
                let last = if self.remote_run().is_some() {
                    last.split('@').next().unwrap_or(last)
                } else {
                    last
                };
                last.to_string()
            }
            Self::External { command } => command.rsplit('/').next().unwrap_or(command).into(),
            _ => self.to_string(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every form the docs name: `(given, canonical)`.
    const FORMS: &[(&str, &str)] = &[
        ("tcn:runs/a", "tcn:runs/a"),
        ("tcn:runs/a@best", "tcn:runs/a"),
        ("tcn:runs/a@latest", "tcn:runs/a@latest"),
        (
            "tcn:models/tcn-pouring-96-v4",
            "tcn:models/tcn-pouring-96-v4",
        ),
        ("tcn:https://host/org/run", "tcn:https://host/org/run"),
        ("tcn:https://host/org/run@v2", "tcn:https://host/org/run@v2"),
        (
            "tcn:https://host/org/run@v2@latest",
            "tcn:https://host/org/run@v2@latest",
        ),
        ("tcn:file:///data/run@latest", "tcn:file:///data/run@latest"),
        ("pixels", "pixels"),
        ("pixels:16", "pixels"),
        ("pixels:8", "pixels:8"),
        ("random-init", "random-init"),
        ("random-init:0", "random-init"),
        ("random-init:7", "random-init:7"),
        (
            "external:python3 client.py --x 1",
            "external:python3 client.py --x 1",
        ),
        ("oracle", "oracle"),
    ];

    #[test]
    fn every_documented_form_round_trips_through_its_canonical_form() {
        for (given, canonical) in FORMS {
            let spec: EmbedderSpec = given.parse().unwrap();
            assert_eq!(spec.to_string(), *canonical, "{given}");
            let again: EmbedderSpec = canonical.parse().unwrap();
            assert_eq!(again, spec, "{given}");
        }
    }

    #[test]
    fn a_published_run_resolves_through_the_callers_fetch_and_nothing_else_does() {
        let spec: EmbedderSpec = "tcn:https://host/org/run@v2@latest".parse().unwrap();
        assert_eq!(spec.remote_run(), Some("https://host/org/run@v2"));
        assert_eq!(spec.label(), "run");
        let local = spec
            .resolve(|url| {
                assert_eq!(url, "https://host/org/run@v2");
                Ok::<_, ()>(PathBuf::from("/cache/run"))
            })
            .unwrap();
        assert_eq!(local.to_string(), "tcn:/cache/run@latest");
        assert_eq!(local.which(), Some(Which::Latest));
        for given in ["tcn:runs/a", "pixels", "oracle", "external:x"] {
            let spec: EmbedderSpec = given.parse().unwrap();
            assert_eq!(spec.remote_run(), None);
            let same = spec.clone().resolve(|_| Err(())).unwrap();
            assert_eq!(same, spec);
        }
        assert_eq!(
            "tcn:runs/deep/run-1/@best"
                .parse::<EmbedderSpec>()
                .unwrap()
                .label(),
            "run-1"
        );
        assert_eq!(
            "pixels:8".parse::<EmbedderSpec>().unwrap().label(),
            "pixels:8"
        );
    }

    #[test]
    fn specs_parse_or_say_what_they_expect() {
        assert_eq!(
            "pixels".parse::<EmbedderSpec>().unwrap(),
            EmbedderSpec::Pixels { side: 16 }
        );
        assert_eq!(
            "pixels:8".parse::<EmbedderSpec>().unwrap(),
            EmbedderSpec::Pixels { side: 8 }
        );
        assert_eq!(
            "random-init:7".parse::<EmbedderSpec>().unwrap(),
            EmbedderSpec::RandomInit { seed: 7 }
        );
        assert_eq!(
            "tcn:runs/a@latest".parse::<EmbedderSpec>().unwrap(),
            EmbedderSpec::Tcn {
                run: "runs/a".into(),
                latest: true
            }
        );
        assert_eq!(
            "oracle".parse::<EmbedderSpec>().unwrap(),
            EmbedderSpec::Oracle
        );
        for bad in ["pixel", "pixels:0", "tcn:", "random-init:x", "oracle:3"] {
            let e = bad.parse::<EmbedderSpec>().unwrap_err().to_string();
            assert!(e.contains(bad), "{e}");
        }
    }
}
