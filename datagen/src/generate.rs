//! The generation pipeline: configuration, splits, and a two-stage loop (physics on a worker
//! thread, rendering and writing on the caller's) that streams episodes into a dataset.

use std::path::Path;
use std::time::Instant;

use phasebench_dataset::info::{DatasetInfo, GeneratorInfo, ImageInfo, Provenance, ViewInfo};
use phasebench_dataset::{DatasetWriter, RunMode, Task, WriteSummary, WriterOptions};
use serde::{Deserialize, Serialize};

use crate::WorldVersion;
use crate::appearance::Preset;
use crate::episode::{self, NUM_PHASES, NUM_VIEWS, view_names};
use crate::render::{AdapterDescription, RenderError, Renderer};

pub use phasebench_dataset::image::RESOLUTION_RANGE;
/// Most episodes one run may generate.
pub const MAX_EPISODES: u32 = 1_000_000;

/// Everything that determines a generated dataset, bit for bit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenConfig {
    /// The task.
    pub task: Task,
    /// In-distribution episodes (split into train / val / test).
    pub episodes: u32,
    /// Out-of-distribution episodes (split `test_ood`).
    pub ood_episodes: u32,
    /// Image width and height.
    pub resolution: u32,
    /// Multisampling: 4 (default) or 1 (faster, aliased edges).
    pub msaa: u32,
    /// Master seed; episode `i` uses [`GenConfig::episode_seed`]`(i)`.
    pub seed: u64,
    /// Fraction of in-distribution episodes in `val`.
    pub val_fraction: f64,
    /// Fraction of in-distribution episodes in `test`.
    pub test_fraction: f64,
    /// The world version simulated ([`crate::WorldVersion`]). Datasets written before this
    /// field existed were made on version 2 (or 1, which is no longer simulated).
    #[serde(default = "version_before_the_field")]
    pub world_version: WorldVersion,
}

fn version_before_the_field() -> WorldVersion {
    WorldVersion::V2
}

/// Errors of generation, each naming the argument or file at fault.
#[derive(Debug, thiserror::Error)]
pub enum GenError {
    /// A bad configuration value.
    #[error("--{argument}: {message}")]
    Config {
        /// The command-line argument.
        argument: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The renderer failed.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// Writing the dataset failed.
    #[error(transparent)]
    Dataset(#[from] phasebench_dataset::DatasetError),
}

impl GenConfig {
    /// `episodes` episodes of `task` with the defaults: 96x96, 4x multisampling, seed 0, 10 %
    /// validation and 10 % test episodes, no out-of-distribution episodes.
    pub fn new(task: Task, episodes: u32) -> Self {
        Self {
            task,
            episodes,
            ood_episodes: 0,
            resolution: 96,
            msaa: 4,
            seed: 0,
            val_fraction: 0.1,
            test_fraction: 0.1,
            world_version: crate::WORLD_VERSION,
        }
    }

    /// The seed episode `id` is simulated from ([`phasebench_dataset::seed::episode_seed`]).
    pub fn episode_seed(&self, id: u64) -> u64 {
        phasebench_dataset::seed::episode_seed(self.seed, id)
    }

    /// Checks every value before any work starts.
    pub fn check(&self) -> Result<(), GenError> {
        let bad = |argument, message: String| Err(GenError::Config { argument, message });
        if self.episodes == 0 && self.ood_episodes == 0 {
            return bad("episodes", "must be at least 1".into());
        }
        if self.episodes > MAX_EPISODES || self.ood_episodes > MAX_EPISODES {
            return bad(
                "episodes",
                format!("at most {MAX_EPISODES} per run (use --shard-index/--num-shards for more)"),
            );
        }
        if !RESOLUTION_RANGE.contains(&self.resolution) {
            return bad(
                "resolution",
                format!(
                    "{} is outside {}..={}",
                    self.resolution,
                    RESOLUTION_RANGE.start(),
                    RESOLUTION_RANGE.end()
                ),
            );
        }
        for (argument, f) in [
            ("val-fraction", self.val_fraction),
            ("test-fraction", self.test_fraction),
        ] {
            if !(0.0..1.0).contains(&f) {
                return bad(argument, format!("{f} is outside [0, 1)"));
            }
        }
        if self.val_fraction + self.test_fraction >= 1.0 {
            return bad(
                "val-fraction",
                "val and test fractions leave no training episodes".into(),
            );
        }
        Ok(())
    }

    /// Episodes of each in-distribution split: (train, val, test).
    pub(crate) fn split_sizes(&self) -> (u32, u32, u32) {
        let n = f64::from(self.episodes);
        #[expect(
            clippy::cast_possible_truncation,
            clippy::cast_sign_loss,
            reason = "within 0..=episodes"
        )]
        let (val, test) = (
            (n * self.val_fraction).round() as u32,
            (n * self.test_fraction).round() as u32,
        );
        (self.episodes - val - test, val, test)
    }

    /// Total episodes.
    pub fn total(&self) -> u32 {
        self.episodes + self.ood_episodes
    }

    /// Split and appearance preset of episode `id`: ids `0..train` are train, then val, then
    /// test, then the out-of-distribution episodes.
    pub fn assignment(&self, id: u64) -> (&'static str, Preset) {
        let (train, val, _) = self.split_sizes();
        let (train, val, id_dist) = (u64::from(train), u64::from(val), u64::from(self.episodes));
        if id < train {
            ("train", Preset::Train)
        } else if id < train + val {
            ("val", Preset::Train)
        } else if id < id_dist {
            ("test", Preset::Train)
        } else {
            ("test_ood", Preset::Ood)
        }
    }

    /// The dataset metadata of this configuration.
    pub fn info(&self) -> DatasetInfo {
        let names = view_names(self.task);
        DatasetInfo {
            format_version: phasebench_dataset::FORMAT_VERSION.to_string(),
            name: format!("phasebench-{}-{}px", self.task, self.resolution),
            version: "0.1.0".to_string(),
            task: self.task,
            num_phases: NUM_PHASES,
            views: (0..NUM_VIEWS)
                .map(|index| ViewInfo {
                    index,
                    name: names[usize::from(index)].to_string(),
                    is_robot_view: index == NUM_VIEWS - 1,
                })
                .collect(),
            image: ImageInfo {
                width: self.resolution,
                height: self.resolution,
                channels: 3,
            },
            splits: std::collections::BTreeMap::new(),
            generator: GeneratorInfo {
                name: "phasebench-datagen".to_string(),
                seed: self.seed,
                config: serde_json::to_value(self).expect("plain struct"),
            },
            provenance: Provenance::default(),
        }
    }
}

/// One slice of a cluster array job: episodes `id` with `id % count == index`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Slice {
    /// This task's index, `0..count`.
    pub index: u32,
    /// Tasks in the job.
    pub count: u32,
}

/// How to run.
#[derive(Debug, Clone, Default)]
pub struct GenOptions {
    /// An existing dataset: refused ([`RunMode::New`]), replaced, or continued, its finished
    /// episodes kept ([`RunMode::Resume`]).
    pub mode: RunMode,
    /// Generate only one slice (then `phasebench dataset merge` the slices).
    pub slice: Option<Slice>,
    /// Written into `info.json`.
    pub provenance: Provenance,
    /// Physics worker threads (0 or 1: one).
    pub workers: usize,
}

/// Where the time went.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct GenTimings {
    /// Frames rendered.
    pub frames: usize,
    /// Physics steps simulated.
    pub physics_steps: usize,
    /// Simulation, summed over worker threads, seconds.
    pub simulate_s: f64,
    /// Rendering, seconds.
    pub render_s: f64,
    /// PNG encoding, Parquet and MCAP writing, seconds.
    pub write_s: f64,
    /// Waiting for the simulation, seconds.
    pub wait_s: f64,
    /// Wall clock, seconds.
    pub total_s: f64,
}

/// Progress after each episode.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Episodes done.
    pub done: u32,
    /// Episodes in the run.
    pub total: u32,
    /// Frames written so far.
    pub frames: usize,
}

/// Opens a renderer for `config`, or says why there is none.
pub fn open_renderer(config: &GenConfig) -> Result<Renderer, GenError> {
    Ok(Renderer::new(
        config.resolution,
        config.resolution,
        config.msaa,
    )?)
}

impl Slice {
    /// Whether episode `id` belongs to this slice (`id % count == index`).
    pub fn holds(self, id: u64) -> bool {
        id % u64::from(self.count) == u64::from(self.index)
    }
}

impl GenOptions {
    /// Checks the slice before any work starts.
    fn check(&self) -> Result<(), GenError> {
        match self.slice {
            Some(slice) if slice.count == 0 || slice.index >= slice.count => {
                Err(GenError::Config {
                    argument: "shard-index",
                    message: format!(
                        "{} is not in 0..{} (--num-shards)",
                        slice.index, slice.count
                    ),
                })
            }
            _ => Ok(()),
        }
    }
}

/// Generates the whole dataset of `config` into `out`.
pub fn generate(
    config: &GenConfig,
    out: &Path,
    options: &GenOptions,
    mut progress: impl FnMut(Progress),
) -> Result<(WriteSummary, GenTimings, AdapterDescription), GenError> {
    config.check()?;
    options.check()?;
    let mut renderer = open_renderer(config)?;
    let writer_options = WriterOptions {
        force: options.mode == RunMode::Replace,
        provenance: Provenance {
            renderer: Some(renderer.adapter().label()),
            ..options.provenance.clone()
        },
        ..WriterOptions::default()
    };
    let mut writer = if options.mode == RunMode::Resume {
        DatasetWriter::resume(out, config.info(), writer_options)?
    } else {
        DatasetWriter::create(out, config.info(), writer_options)?
    };
    let start = Instant::now();
    let mut timings = GenTimings::default();
    let done_before = writer.completed();
    let ids: Vec<u64> = (0..u64::from(config.total()))
        .filter(|&id| options.slice.is_none_or(|s| s.holds(id)) && !done_before.contains(&id))
        .collect();
    let total = u32::try_from(ids.len()).unwrap_or(u32::MAX);
    // Physics runs on worker threads, a few episodes ahead; rendering and writing stay on this
    // thread, in episode order. Episodes are independent (each has its own seed), so the
    // result does not depend on how many workers there are.
    let workers = options.workers.max(1).min(ids.len().max(1));
    let next = std::sync::atomic::AtomicUsize::new(0);
    std::thread::scope(|scope| -> Result<(), GenError> {
        let (sender, receiver) = std::sync::mpsc::sync_channel(2 * workers);
        for _ in 0..workers {
            let sender = sender.clone();
            let (next, ids) = (&next, &ids);
            scope.spawn(move || {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(&id) = ids.get(i) else { return };
                    let (_, preset) = config.assignment(id);
                    let t = Instant::now();
                    let sim = episode::simulate(
                        config.task,
                        id,
                        config.episode_seed(id),
                        preset,
                        config.resolution,
                        config.world_version,
                    );
                    if sender.send((i, sim, t.elapsed())).is_err() {
                        return; // the writer stopped
                    }
                }
            });
        }
        drop(sender);
        let mut ready = std::collections::BTreeMap::new();
        for (done, &id) in ids.iter().enumerate() {
            let t = Instant::now();
            let (sim, sim_time) = loop {
                if let Some(item) = ready.remove(&done) {
                    break item;
                }
                let Ok((i, sim, time)) = receiver.recv() else {
                    return Ok(());
                };
                ready.insert(i, (sim, time));
            };
            timings.wait_s += t.elapsed().as_secs_f64();
            timings.simulate_s += sim_time.as_secs_f64();
            timings.physics_steps += sim.physics_steps;
            let (split, _) = config.assignment(id);
            let t = Instant::now();
            let episode = episode::render(sim, &mut renderer, split)?;
            timings.render_s += t.elapsed().as_secs_f64();
            timings.frames += episode.frames.len();
            let t = Instant::now();
            writer.add_episode(episode)?;
            timings.write_s += t.elapsed().as_secs_f64();
            progress(Progress {
                done: u32::try_from(done + 1).unwrap_or(u32::MAX),
                total,
                frames: timings.frames,
            });
        }
        Ok(())
    })?;
    let t = Instant::now();
    let summary = match options.slice {
        Some(slice) => {
            let record = writer.finish_slice(slice.index, slice.count)?;
            WriteSummary {
                root: out.to_path_buf(),
                episodes: record.episodes.len(),
                frames: timings.frames,
                files: 0,
                bytes: 0,
            }
        }
        None => writer.finish()?,
    };
    timings.write_s += t.elapsed().as_secs_f64();
    timings.total_s = start.elapsed().as_secs_f64();
    Ok((summary, timings, renderer.adapter()))
}
