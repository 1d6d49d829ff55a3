//! The phasebench dataset format, version 1: the contract every other crate speaks.
//!
//! This crate owns the on-disk layout ([`layout`]), the metadata ([`info`], [`stats`],
//! [`manifest`], the dataset card), the Parquet shard schema ([`schema`], [`shard`]), the MCAP
//! episode logs ([`episode_log`]), a streaming [`writer`], lazy and bulk [`reader`]s, and
//! [`validate`], the typed [`scene`] records of the episode logs, the [`seed`] rule every random
//! stream follows, and a tiny procedural [`fixture`] generator for tests. Publishing and
//! downloading (object storage, the network) live in `phasebench-hub`.
//!
//! It does not simulate, render, train or talk to the network: it never depends on rapier, wgpu,
//! burn, tokio or object_store (CI checks this with `cargo tree`), so anything that only reads
//! or writes data stays light.
//!
//! ```no_run
//! use phasebench_dataset::{Dataset, validate::validate};
//! let report = validate(std::path::Path::new("my-dataset"));
//! assert!(report.is_ok());
//! let ds = Dataset::open(std::path::Path::new("my-dataset"))?;
//! let train = ds.load_split("train")?; // images: [N, H, W, 3] u8
//! # Ok::<(), phasebench_dataset::DatasetError>(())
//! ```

pub mod card;
pub mod episode_log;
pub mod error;
pub mod fixture;
pub mod frame;
pub mod fsutil;
pub mod image;
pub mod info;
pub mod layout;
pub mod lerobot;
pub mod manifest;
pub mod merge;
pub mod preview;
pub mod reader;
pub mod rollout_log;
pub mod scene;
pub mod schema;
pub mod seed;
pub mod shard;
pub mod source;
pub mod stats;
pub mod text;
pub mod validate;
pub mod writer;

pub use error::{DatasetError, Result};
pub use frame::{Camera, Episode, Frame, FrameKey, FrameRow};
pub use fsutil::RunMode;
pub use info::{DatasetInfo, FORMAT_VERSION, Task};
pub use reader::{Dataset, DecodedSplit};
pub use scene::SceneState;
pub use writer::{DatasetWriter, WriteSummary, WriterOptions};
