//! `external:CMD`: an embedder in another process (PyTorch, JAX, ...), spoken to in the Arrow
//! IPC stream format over its stdin and stdout.
//!
//! Protocol version 1:
//! - The harness starts `sh -c CMD` (stdin and stdout piped, stderr kept for error messages)
//!   and writes one Arrow IPC *stream* to its stdin. Schema: `height: uint32`, `width: uint32`,
//!   `image: binary` (row-major RGB, `height * width * 3` bytes), schema metadata
//!   `phasebench.protocol = "1"`. Each record batch is one request of N >= 1 images.
//! - The child writes one Arrow IPC stream to its stdout: schema `embedding:
//!   fixed_size_list<float32>[D]` (D >= 1, the same for the whole stream), and for every
//!   request exactly one record batch of N rows, in order, flushed.
//! - The harness closes the child's stdin (end of stream) when it is done; the child then
//!   exits. A child still running 5 s later is killed.
//! - Errors, each naming the command: the child exits or closes stdout (with its exit status
//!   and the end of its stderr), does not answer a batch within the timeout (60 s by default;
//!   it is killed), answers with another row count, another width than before, a type other
//!   than fixed-size lists of f32, or values that are NaN or infinite.
//!
//! `benchmarks/external/pixels_client.py` is a complete client (it reproduces the built-in
//! `pixels` embedder); a test runs it.

use std::io::{BufWriter, Read};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use arrow::array::{Array, AsArray, BinaryArray, RecordBatch, UInt32Array};
use arrow::datatypes::{DataType, Field, Float32Type, Schema};
use arrow::ipc::reader::StreamReader;
use arrow::ipc::writer::StreamWriter;

use crate::embedder::api::{EmbedError, Embedder};

/// Protocol version, in the request schema's metadata.
pub const PROTOCOL_VERSION: &str = "1";

/// How long a child may take to answer one batch.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(60);

type Reply = Result<RecordBatch, String>;

struct Session {
    child: Child,
    writer: Option<StreamWriter<BufWriter<ChildStdin>>>,
    replies: Receiver<Reply>,
    dim: Option<usize>,
}

/// An embedder in a child process (see the module docs for the protocol).
pub struct External {
    command: String,
    timeout: Duration,
    session: Mutex<Session>,
    stderr: Arc<Mutex<Vec<u8>>>,
    dim: usize,
}

fn request_schema() -> Arc<Schema> {
    Arc::new(
        Schema::new(vec![
            Field::new("height", DataType::UInt32, false),
            Field::new("width", DataType::UInt32, false),
            Field::new("image", DataType::Binary, false),
        ])
        .with_metadata(
            [(
                "phasebench.protocol".to_string(),
                PROTOCOL_VERSION.to_string(),
            )]
            .into(),
        ),
    )
}

impl External {
    /// Starts `command` and learns its width from a first request (one black `probe` image of
    /// `[H, W]`), with `timeout` per batch.
    pub fn start(command: &str, probe: [u32; 2], timeout: Duration) -> Result<Self, EmbedError> {
        let fail = |message: String| EmbedError::External {
            command: command.to_string(),
            message,
        };
        let mut child = Command::new("sh")
            .arg("-c")
            .arg(command)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| fail(format!("cannot start: {e}")))?;
        let stdin = child.stdin.take().expect("piped");
        let stdout = child.stdout.take().expect("piped");
        let mut err_pipe = child.stderr.take().expect("piped");
        let stderr = Arc::new(Mutex::new(Vec::new()));
        let sink = Arc::clone(&stderr);
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while let Ok(n @ 1..) = err_pipe.read(&mut buf) {
                sink.lock()
                    .expect("stderr buffer")
                    .extend_from_slice(&buf[..n]);
            }
        });
        let (send, replies) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let reader = match StreamReader::try_new(stdout, None) {
                Ok(r) => r,
                Err(e) => {
                    let _ = send.send(Err(format!("no Arrow IPC stream on stdout: {e}")));
                    return;
                }
            };
            for batch in reader {
                let reply = batch.map_err(|e| format!("unreadable reply: {e}"));
                let failed = reply.is_err();
                if send.send(reply).is_err() || failed {
                    return;
                }
            }
            let _ = send.send(Err("closed its stdout".into()));
        });
        let writer = StreamWriter::try_new(BufWriter::new(stdin), &request_schema())
            .map_err(|e| fail(format!("cannot write to its stdin: {e}")))?;
        let mut external = Self {
            command: command.to_string(),
            timeout,
            session: Mutex::new(Session {
                child,
                writer: Some(writer),
                replies,
                dim: None,
            }),
            stderr,
            dim: 0,
        };
        let black = vec![0u8; (probe[0] * probe[1] * 3) as usize];
        let first = external.request(&[&black], probe)?;
        external.dim = first.len();
        Ok(external)
    }

    fn fail(&self, message: impl Into<String>) -> EmbedError {
        let tail = {
            let err = self.stderr.lock().expect("stderr buffer");
            let text = String::from_utf8_lossy(&err);
            let lines: Vec<&str> = text.lines().collect();
            lines[lines.len().saturating_sub(5)..].join("\n")
        };
        let mut message = message.into();
        if !tail.is_empty() {
            message = format!("{message}; its stderr ends:\n{tail}");
        }
        EmbedError::External {
            command: self.command.clone(),
            message,
        }
    }

    /// Sends one batch and returns `[N, D]`.
    fn request(&self, images: &[&[u8]], [h, w]: [u32; 2]) -> Result<Vec<f32>, EmbedError> {
        let mut s = self.session.lock().expect("one request at a time");
        let batch = RecordBatch::try_new(
            request_schema(),
            vec![
                Arc::new(UInt32Array::from(vec![h; images.len()])),
                Arc::new(UInt32Array::from(vec![w; images.len()])),
                Arc::new(BinaryArray::from_iter_values(images.iter().copied())),
            ],
        )
        .expect("the request schema");
        let sent = match s.writer.as_mut() {
            Some(writer) => writer.write(&batch).and_then(|()| writer.flush()),
            None => return Err(self.fail("was stopped")),
        };
        if let Err(e) = sent {
            // The child stopped reading; what its stdout held instead (not Arrow IPC, or
            // closed) says more than the broken pipe, and arrives as soon as the reader sees
            // it, whichever of the two the scheduler let happen first.
            let said = match s.replies.recv_timeout(Duration::from_secs(2)) {
                Ok(Err(problem)) => format!(": {problem}"),
                _ => String::new(),
            };
            let status = s.child.try_wait().ok().flatten();
            return Err(self.fail(format!(
                "cannot send a batch ({e}){said}; exit status {status:?}"
            )));
        }
        let reply = match s.replies.recv_timeout(self.timeout) {
            Ok(Ok(batch)) => batch,
            Ok(Err(problem)) => {
                let status = s.child.wait().ok();
                return Err(self.fail(format!("{problem} (exit status {status:?})")));
            }
            Err(RecvTimeoutError::Timeout) => {
                let _ = s.child.kill();
                let _ = s.child.wait();
                return Err(self.fail(format!(
                    "no answer to a batch of {} images within {:.0} s; killed",
                    images.len(),
                    self.timeout.as_secs_f64()
                )));
            }
            Err(RecvTimeoutError::Disconnected) => {
                let status = s.child.wait().ok();
                return Err(self.fail(format!("stopped answering (exit status {status:?})")));
            }
        };
        let values = check_reply(&reply, images.len(), &mut s.dim).map_err(|m| self.fail(m))?;
        Ok(values)
    }
}

/// The embeddings of a reply, checked: `n` rows, fixed-size lists of finite f32, the width of
/// earlier replies.
fn check_reply(reply: &RecordBatch, n: usize, dim: &mut Option<usize>) -> Result<Vec<f32>, String> {
    if reply.num_rows() != n {
        return Err(format!(
            "answered {} rows to a batch of {n} images",
            reply.num_rows()
        ));
    }
    let column = reply
        .column_by_name("embedding")
        .ok_or("answered without an \"embedding\" column")?;
    let list = column.as_fixed_size_list_opt().ok_or_else(|| {
        format!(
            "\"embedding\" is {}, not fixed_size_list<float32>",
            column.data_type()
        )
    })?;
    let width = usize::try_from(list.value_length()).unwrap_or(0);
    if width == 0 {
        return Err("answered embeddings of width 0".into());
    }
    if let Some(d) = *dim
        && d != width
    {
        return Err(format!("answered width {width} after width {d}"));
    }
    *dim = Some(width);
    let values = list
        .values()
        .as_primitive_opt::<Float32Type>()
        .ok_or_else(|| format!("\"embedding\" holds {}, not float32", list.value_type()))?;
    if list.null_count() > 0 || values.null_count() > 0 {
        return Err("answered null embeddings".into());
    }
    let start = list.offset() * width;
    let out = values.values()[start..start + n * width].to_vec();
    if let Some(i) = out.iter().position(|v| !v.is_finite()) {
        return Err(format!(
            "answered a non-finite value ({}) in row {}",
            out[i],
            i / width
        ));
    }
    Ok(out)
}

impl Embedder for External {
    fn dim(&self) -> usize {
        self.dim
    }

    fn embed(&self, images: &[&[u8]], size: [u32; 2]) -> Result<Vec<f32>, EmbedError> {
        self.request(images, size)
    }
}

impl Drop for External {
    fn drop(&mut self) {
        let Ok(mut s) = self.session.lock() else {
            return;
        };
        // End of stream: a well-behaved child exits on its own.
        if let Some(mut writer) = s.writer.take() {
            let _ = writer.finish();
        }
        for _ in 0..50 {
            if matches!(s.child.try_wait(), Ok(Some(_))) {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let _ = s.child.kill();
        let _ = s.child.wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SIZE: [u32; 2] = [4, 4];

    /// Python importing pyarrow takes seconds on a loaded 2-core machine (a training run or a
    /// parallel test beside it): the children that answer get a timeout no load reaches, and
    /// only the hang test waits for the short one.
    fn start(command: &str) -> Result<External, EmbedError> {
        External::start(command, SIZE, Duration::from_secs(60))
    }

    /// A Python child that answers every batch with `rows(n)` rows of `width(i)` values `value`
    /// (i: the batch index, from 0 for the probe).
    fn python(body: &str) -> String {
        let script = format!(
            "import sys, pyarrow as pa\n\
             r = pa.ipc.open_stream(sys.stdin.buffer)\n\
             w = None\n\
             for i, b in enumerate(r):\n\
             {body}\n\
             \x20   t = pa.list_(pa.float32(), width)\n\
             \x20   batch = pa.record_batch([pa.array([[value] * width] * rows, type=t)], names=['embedding'])\n\
             \x20   w = w or pa.ipc.new_stream(sys.stdout.buffer, batch.schema)\n\
             \x20   w.write_batch(batch)\n\
             \x20   sys.stdout.buffer.flush()\n"
        );
        // One file per script (FNV-1a of its text): tests run in parallel.
        let hash = script.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
        });
        let path = std::env::temp_dir().join(format!(
            "phasebench-external-{}-{hash:016x}.py",
            std::process::id()
        ));
        std::fs::write(&path, script).unwrap();
        format!("python3 {}", path.display())
    }

    fn message(r: Result<External, EmbedError>) -> String {
        match r {
            Ok(_) => panic!("the child should have been refused"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn a_well_behaved_child_embeds_batches() {
        let cmd = python("    rows, width, value = b.num_rows, 3, 0.5");
        let e = start(&cmd).unwrap();
        assert_eq!(e.dim(), 3);
        let img = [7u8; 48];
        let out = e.embed(&[&img, &img], SIZE).unwrap();
        assert_eq!(out, [0.5; 6]);
    }

    #[test]
    fn a_child_that_dies_is_reported_with_its_stderr() {
        let m = message(start("echo boom >&2; exit 3"));
        assert!(
            m.contains("`echo boom >&2; exit 3`") && m.contains("boom"),
            "{m}"
        );
    }

    #[test]
    fn a_child_that_hangs_is_killed_after_the_timeout() {
        let started = std::time::Instant::now();
        let m = message(External::start(
            "cat > /dev/null",
            SIZE,
            Duration::from_secs(2),
        ));
        assert!(m.contains("no answer") && m.contains("killed"), "{m}");
        assert!(started.elapsed() < Duration::from_secs(10));
    }

    #[test]
    fn wrong_rows_nan_widths_and_types_are_refused() {
        let m = message(start(&python(
            "    rows, width, value = b.num_rows + 1, 3, 0.5",
        )));
        assert!(m.contains("answered 2 rows to a batch of 1 images"), "{m}");
        let m = message(start(&python(
            "    rows, width, value = b.num_rows, 3, float('nan')",
        )));
        assert!(m.contains("non-finite value (NaN) in row 0"), "{m}");
        // pyarrow cannot change the width within a stream: the child fails, and says so.
        let e = start(&python("    rows, width, value = b.num_rows, 3 + i, 1.0")).unwrap();
        let m = e.embed(&[&[0u8; 48]], SIZE).unwrap_err().to_string();
        assert!(
            m.contains("exit status") && m.contains("its stderr ends"),
            "{m}"
        );
        let m = message(start("printf 'not arrow'"));
        assert!(m.contains("Arrow IPC"), "{m}");
        // The same child when the first batch cannot be sent at all (a probe larger than a
        // pipe's buffer: the write still blocks when the child exits without reading, so the
        // pipe breaks every time; with a small probe that happens only when the child exits
        // first): the message still says what the child wrote instead.
        let m = message(External::start(
            "printf 'not arrow'",
            [256, 256],
            Duration::from_secs(60),
        ));
        assert!(
            m.contains("cannot send a batch") && m.contains("no Arrow IPC stream"),
            "{m}"
        );
    }

    fn reply(width: i32, values: Vec<f32>) -> RecordBatch {
        let field = Arc::new(Field::new("item", DataType::Float32, true));
        let list = arrow::array::FixedSizeListArray::new(
            field,
            width,
            Arc::new(arrow::array::Float32Array::from(values)),
            None,
        );
        RecordBatch::try_from_iter([("embedding", Arc::new(list) as arrow::array::ArrayRef)])
            .unwrap()
    }

    #[test]
    fn replies_are_checked_row_by_row() {
        let mut dim = None;
        assert_eq!(
            check_reply(&reply(2, vec![1.0, 2.0, 3.0, 4.0]), 2, &mut dim).unwrap(),
            [1.0, 2.0, 3.0, 4.0]
        );
        assert_eq!(dim, Some(2));
        let e = check_reply(&reply(4, vec![0.0; 8]), 2, &mut dim).unwrap_err();
        assert!(e.contains("answered width 4 after width 2"), "{e}");
        let e = check_reply(&reply(2, vec![0.0, f32::INFINITY]), 1, &mut dim).unwrap_err();
        assert!(e.contains("non-finite value (inf) in row 0"), "{e}");
        let e = check_reply(&reply(2, vec![0.0; 6]), 2, &mut dim).unwrap_err();
        assert!(e.contains("answered 3 rows to a batch of 2"), "{e}");
    }
}
