//! Running stages: this executable as a subprocess per stage, its output to the stage's log, a
//! progress bar over the stages, and `--resume` for an interrupted training run or suite.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::{Context, Result, bail};

use super::plan::Stage;
use super::record::{StageRecord, hash_tree, record_path};

pub(super) fn command_line(args: &[String]) -> String {
    let quote = |a: &String| {
        if a.contains(' ') || a.is_empty() {
            format!("'{a}'")
        } else {
            a.clone()
        }
    };
    format!(
        "phasebench {}",
        args.iter().map(quote).collect::<Vec<_>>().join(" ")
    )
}

/// A line above the progress bar (on a terminal) or on stderr (in logs and pipes).
pub(super) fn say(bar: &indicatif::ProgressBar, tty: bool, line: &str) {
    if tty {
        bar.println(line);
    } else {
        eprintln!("{line}");
    }
}

pub(super) fn progress_bar(len: usize, tty: bool) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:24} {pos}/{len} stages | {prefix}: {wide_msg}",
        )
        .expect("valid template"),
    );
    if tty {
        bar.enable_steady_tick(std::time::Duration::from_millis(200));
    } else {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar
}

/// Where a stage runs: the pipeline's output, this executable, the display.
pub(super) struct Runner<'a> {
    pub(super) out: &'a Path,
    pub(super) exe: PathBuf,
    pub(super) bar: indicatif::ProgressBar,
    pub(super) tty: bool,
}

impl Runner<'_> {
    /// Runs one stage (continuing an interrupted training run or suite of the same fingerprint) and
    /// records it.
    pub(super) fn execute(&self, st: &Stage, fp: &str, label: &str) -> Result<StageRecord> {
        let mut stage_args = st.args.clone();
        let partial = self.out.join(".stages").join(format!("{}.started", st.id));
        if let Some(marker) = &st.resume_marker {
            let same = std::fs::read_to_string(&partial).is_ok_and(|f| f == fp);
            if same && marker.exists() {
                stage_args.push("--resume".into());
            } else {
                stage_args.push("--force".into());
            }
        }
        std::fs::write(&partial, fp)
            .with_context(|| format!("{}: cannot write", partial.display()))?;
        let _ = std::fs::remove_file(record_path(self.out, &st.id));
        say(
            &self.bar,
            self.tty,
            &format!("{label} run {}: {}", st.id, command_line(&stage_args)),
        );
        let t0 = Instant::now();
        let log_path = self.out.join("logs").join(format!("{}.log", st.id));
        run_stage(&self.exe, &stage_args, &log_path, &self.bar).with_context(|| {
            format!(
                "stage {} failed (log: {}); rerun the same command to resume",
                st.id,
                log_path.display()
            )
        })?;
        let rec = StageRecord {
            fingerprint: fp.to_string(),
            command: command_line(&stage_args),
            files: hash_tree(&st.output)?,
            seconds: t0.elapsed().as_secs_f64(),
        };
        if rec.files.is_empty() {
            bail!(
                "stage {}: wrote nothing into {}",
                st.id,
                st.output.display()
            );
        }
        phasebench_dataset::fsutil::write_json_atomic(&record_path(self.out, &st.id), &rec)?;
        let _ = std::fs::remove_file(&partial);
        say(
            &self.bar,
            self.tty,
            &format!("      done {} in {:.1} s", st.id, rec.seconds),
        );
        Ok(rec)
    }
}

/// Runs one stage, its stdout and stderr into `log`, the last line it printed shown on `bar`.
fn run_stage(exe: &Path, args: &[String], log: &Path, bar: &indicatif::ProgressBar) -> Result<()> {
    let mut file =
        std::fs::File::create(log).with_context(|| format!("{}: cannot create", log.display()))?;
    writeln!(file, "$ {}", command_line(args))?;
    let mut child = Command::new(exe)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("cannot start {}", exe.display()))?;
    let stdout = child.stdout.take().context("no stdout")?;
    let stderr = child.stderr.take().context("no stderr")?;
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let tx2 = tx.clone();
    let a = std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let b = std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx2.send(line);
        }
    });
    let mut tail: Vec<String> = Vec::new();
    for line in rx {
        writeln!(file, "{line}")?;
        let shown: String = line.chars().take(100).collect();
        bar.set_message(shown);
        tail.push(line);
        if tail.len() > 20 {
            tail.remove(0);
        }
    }
    let _ = a.join();
    let _ = b.join();
    let status = child.wait()?;
    if !status.success() {
        bail!(
            "{} exited with {status}; its last lines:\n{}",
            command_line(args),
            tail.join("\n")
        );
    }
    Ok(())
}
