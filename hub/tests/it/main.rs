//! Publishing and downloading (issue #5): a local directory store and a real HTTP server on
//! loopback; interrupted downloads resume, corruption and path traversal are refused.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use phasebench_dataset::fixture::{FixtureConfig, write_fixture};
use phasebench_dataset::manifest::Manifest;
use phasebench_dataset::validate::validate;
use phasebench_dataset::{DatasetError, WriterOptions};
use phasebench_hub::{self as remote, Progress, RemoteError, TransferOptions};

/// A small fixture config.
fn small_config() -> FixtureConfig {
    FixtureConfig {
        train_episodes: 3,
        val_episodes: 1,
        resolution: 20,
        seed: 7,
        ..FixtureConfig::default()
    }
}

fn quiet(_: Progress) {}

fn options() -> TransferOptions {
    TransferOptions {
        jobs: 1,
        retries: 0,
        backoff: Duration::from_millis(1),
    }
}

fn file_url(dir: &Path) -> String {
    format!("file://{}", dir.display())
}

fn dataset(dir: &Path) -> PathBuf {
    let root = dir.join("dataset");
    write_fixture(&root, &small_config(), WriterOptions::default()).unwrap();
    root
}

/// A tiny HTTP file server (GET, HEAD, PUT, MKCOL) over `root`, on loopback, with fault
/// injection: while `fail_after` is set, every GET after that many successful ones answers 500.
struct Server {
    url: String,
    root: PathBuf,
    gets: Arc<Mutex<Vec<String>>>,
    fail_after: Arc<Mutex<Option<usize>>>,
    served: Arc<AtomicUsize>,
}

impl Server {
    fn start(root: &Path) -> Self {
        let server = tiny_http::Server::http("127.0.0.1:0").unwrap();
        let port = server.server_addr().to_ip().unwrap().port();
        let gets = Arc::new(Mutex::new(Vec::new()));
        let fail_after = Arc::new(Mutex::new(None::<usize>));
        let served = Arc::new(AtomicUsize::new(0));
        let (g, f, s, dir) = (
            gets.clone(),
            fail_after.clone(),
            served.clone(),
            root.to_path_buf(),
        );
        std::thread::spawn(move || {
            for mut rq in server.incoming_requests() {
                let rel = rq.url().trim_start_matches('/').to_string();
                if rel.split('/').any(|p| p == "..") {
                    let _ = rq.respond(tiny_http::Response::empty(400));
                    continue;
                }
                let path = dir.join(&rel);
                let response = match rq.method().as_str() {
                    "GET" | "HEAD" => {
                        let get = rq.method().as_str() == "GET";
                        let limit = *f.lock().unwrap();
                        if get && limit.is_some_and(|n| s.load(Ordering::SeqCst) >= n) {
                            tiny_http::Response::from_string("injected failure")
                                .with_status_code(500)
                        } else if let Ok(bytes) = std::fs::read(&path) {
                            if get {
                                s.fetch_add(1, Ordering::SeqCst);
                                g.lock().unwrap().push(rel.clone());
                                // A Content-Length, never chunked (object_store wants it).
                                tiny_http::Response::from_data(bytes)
                                    .with_chunked_threshold(usize::MAX)
                            } else {
                                // HEAD: the size, no body (tiny_http would rewrite the
                                // Content-Length of an empty response, so write it raw).
                                let mut w = rq.into_writer();
                                let head = format!(
                                    "HTTP/1.1 200 OK\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
                                    bytes.len()
                                );
                                let _ = std::io::Write::write_all(&mut w, head.as_bytes());
                                let _ = std::io::Write::flush(&mut w);
                                continue;
                            }
                        } else {
                            tiny_http::Response::from_string("not found").with_status_code(404)
                        }
                    }
                    "PUT" => {
                        let mut body = Vec::new();
                        std::io::Read::read_to_end(rq.as_reader(), &mut body).unwrap();
                        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
                        std::fs::write(&path, body).unwrap();
                        tiny_http::Response::from_string("").with_status_code(201)
                    }
                    "MKCOL" => {
                        std::fs::create_dir_all(&path).unwrap();
                        tiny_http::Response::from_string("").with_status_code(201)
                    }
                    _ => tiny_http::Response::from_string("").with_status_code(405),
                };
                let _ = rq.respond(response);
            }
        });
        Self {
            url: format!("http://127.0.0.1:{port}/repo"),
            root: root.join("repo"),
            gets,
            fail_after,
            served,
        }
    }

    fn take_gets(&self) -> Vec<String> {
        std::mem::take(&mut *self.gets.lock().unwrap())
    }
}

#[test]
fn publish_and_download_through_a_directory_store() {
    let dir = tempfile::tempdir().unwrap();
    let data = dataset(dir.path());
    let store = dir.path().join("store");
    let url = file_url(&store);
    let published =
        remote::publish(&data, &url, Some("v1"), Some("latest"), &options(), &quiet).unwrap();
    let files = Manifest::read(&data).unwrap().files.len();
    assert_eq!((published.uploaded, published.files), (files, files));
    assert!(store.join("revisions/v1/manifest.json").is_file());
    assert!(store.join("tags/latest.json").is_file());

    // Publishing the same bytes again uploads nothing.
    let again = remote::publish(&data, &url, Some("v1"), None, &options(), &quiet).unwrap();
    assert_eq!(again.uploaded, 0);

    // Download by tag: a valid, identical dataset.
    let out = dir.path().join("copy");
    let got = remote::download(&url, &out, false, &options(), &quiet).unwrap();
    assert_eq!(
        (got.revision.as_str(), got.fetched, got.skipped),
        ("v1", files, 0)
    );
    assert!(validate(&out).is_ok(), "{:?}", validate(&out).problems);
    assert_eq!(
        std::fs::read(data.join("manifest.json")).unwrap(),
        std::fs::read(out.join("manifest.json")).unwrap()
    );
    assert!(!out.join(".phasebench-download.json").exists());

    // Downloading again verifies and fetches nothing.
    let again = remote::download(&format!("{url}@v1"), &out, false, &options(), &quiet).unwrap();
    assert_eq!((again.fetched, again.skipped), (0, files));

    // A revision is immutable: other bytes under v1 are refused, under v2 accepted; the tag
    // moves, v1 stays what it was.
    std::fs::write(data.join("README.md"), "# changed card\n").unwrap();
    Manifest::build(&data).unwrap().write(&data).unwrap();
    let refused = remote::publish(&data, &url, Some("v1"), Some("latest"), &options(), &quiet);
    assert!(
        matches!(refused, Err(RemoteError::RevisionExists { ref revision, .. }) if revision == "v1"),
        "{refused:?}"
    );
    let v2 = remote::publish(&data, &url, None, Some("latest"), &options(), &quiet).unwrap();
    assert_eq!(v2.revision.len(), 16, "content-derived revision");
    assert_eq!(v2.uploaded, files, "a new revision holds every file");
    let latest = dir.path().join("latest");
    remote::download(&url, &latest, false, &options(), &quiet).unwrap();
    assert_eq!(
        std::fs::read_to_string(latest.join("README.md")).unwrap(),
        "# changed card\n"
    );
    let old = dir.path().join("old");
    remote::download(&format!("{url}@v1"), &old, false, &options(), &quiet).unwrap();
    assert_ne!(
        std::fs::read_to_string(old.join("README.md")).unwrap(),
        "# changed card\n"
    );

    // A different dataset already in the target is not overwritten without --force.
    let over = remote::download(&format!("{url}@v1"), &latest, false, &options(), &quiet);
    assert!(matches!(over, Err(RemoteError::Target { .. })), "{over:?}");

    // Unknown revision: a clear not-found naming the URL.
    let missing = remote::download(
        &format!("{url}@nope"),
        &dir.path().join("x"),
        false,
        &options(),
        &quiet,
    );
    let message = missing.unwrap_err().to_string();
    assert!(
        message.contains("revisions/nope/manifest.json") && message.contains("not found"),
        "{message}"
    );
}

#[test]
fn http_publish_download_resume_and_corruption() {
    let dir = tempfile::tempdir().unwrap();
    let data = dataset(dir.path());
    let server_root = dir.path().join("www");
    std::fs::create_dir_all(&server_root).unwrap();
    let server = Server::start(&server_root);
    // Publish over HTTP PUT.
    remote::publish(
        &data,
        &server.url,
        Some("r1"),
        Some("latest"),
        &options(),
        &quiet,
    )
    .unwrap();
    assert!(server.root.join("revisions/r1/manifest.json").is_file());
    let manifest = Manifest::read(&data).unwrap();
    let files = manifest.files.len();
    server.take_gets();

    // Interrupted midway: after 3 files every request fails.
    *server.fail_after.lock().unwrap() = Some(server.served.load(Ordering::SeqCst) + 4);
    let out = dir.path().join("copy");
    let failed = remote::download(&server.url, &out, false, &options(), &quiet);
    assert!(
        matches!(failed, Err(RemoteError::Transfer { .. })),
        "{failed:?}"
    );
    assert!(failed.unwrap_err().to_string().contains("127.0.0.1"));
    assert!(
        !out.join("manifest.json").exists(),
        "an interrupted download must not look complete"
    );
    assert!(phasebench_dataset::Dataset::open(&out).is_err());
    let first: BTreeSet<String> = server.take_gets().into_iter().collect();
    // The tag and the manifest, then 2 files.
    assert_eq!(first.len(), 4, "{first:?}");
    let no_partials = walk(&out).iter().all(|p| !p.ends_with(".partial"));
    assert!(no_partials, "{:?}", walk(&out));

    // Resume: only what is missing is fetched.
    *server.fail_after.lock().unwrap() = None;
    let resumed = remote::download(&server.url, &out, false, &options(), &quiet).unwrap();
    assert_eq!((resumed.fetched, resumed.skipped), (files - 2, 2));
    let second = server.take_gets();
    let refetched: Vec<_> = second
        .iter()
        .filter(|g| {
            first.contains(*g) && !g.ends_with("manifest.json") && !g.starts_with("repo/tags/")
        })
        .collect();
    assert!(refetched.is_empty(), "fetched again: {refetched:?}");
    assert_eq!(
        second.len(),
        files - 2 + 2,
        "tag + manifest + the missing files: {second:?}"
    );
    assert!(validate(&out).is_ok(), "{:?}", validate(&out).problems);

    // A corrupted file on the server: fetched twice, then a clear error naming it.
    let victim = &manifest.files[0].path;
    let path = server.root.join("revisions/r1").join(victim);
    let mut bytes = std::fs::read(&path).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0xff;
    std::fs::write(&path, bytes).unwrap();
    server.take_gets();
    let fresh = dir.path().join("fresh");
    let corrupted = remote::download(
        &format!("{}@r1", server.url),
        &fresh,
        false,
        &options(),
        &quiet,
    );
    let message = corrupted.as_ref().unwrap_err().to_string();
    assert!(
        matches!(corrupted, Err(RemoteError::Corrupted { .. })),
        "{message}"
    );
    assert!(
        message.contains(victim) && message.contains("sha256"),
        "{message}"
    );
    let victim_gets = server
        .take_gets()
        .iter()
        .filter(|g| g.ends_with(victim.as_str()))
        .count();
    assert_eq!(victim_gets, 2, "re-fetched once");
    assert!(!fresh.join("manifest.json").exists());
    assert!(
        !fresh.join(victim).exists(),
        "a bad file is never renamed into place"
    );

    // An unknown revision: a 404 that names the URL.
    let nothing = remote::download(
        &format!("{}@missing", server.url),
        &dir.path().join("y"),
        false,
        &options(),
        &quiet,
    );
    let message = nothing.unwrap_err().to_string();
    assert!(
        message.contains("127.0.0.1") && message.contains("not found"),
        "{message}"
    );
}

#[test]
fn path_traversal_in_a_remote_manifest_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("store");
    let rev = store.join("revisions/evil");
    std::fs::create_dir_all(&rev).unwrap();
    for bad in ["../escape.txt", "/etc/hostname", "a/../../b"] {
        let manifest = serde_json::json!({
            "format_version": "1.0",
            "files": [{"path": bad, "bytes": 3, "sha256": "00"}],
        });
        std::fs::write(rev.join("manifest.json"), manifest.to_string()).unwrap();
        let target = dir.path().join("target");
        let result = remote::download(
            &format!("{}@evil", file_url(&store)),
            &target,
            false,
            &options(),
            &quiet,
        );
        assert!(
            matches!(
                result,
                Err(RemoteError::Local(DatasetError::UnsafePath { .. }))
            ),
            "{bad}: {result:?}"
        );
        assert!(!dir.path().join("escape.txt").exists());
        assert!(
            !target.exists() || walk(&target).is_empty(),
            "nothing written for {bad}"
        );
    }
}

#[test]
fn a_corrupt_local_dataset_is_not_published() {
    let dir = tempfile::tempdir().unwrap();
    let data = dataset(dir.path());
    let entry = Manifest::read(&data).unwrap().files[0].path.clone();
    let path = data.join(&entry);
    let mut bytes = std::fs::read(&path).unwrap();
    bytes[0] ^= 1;
    std::fs::write(&path, bytes).unwrap();
    let store = dir.path().join("store");
    let result = remote::publish(
        &data,
        &file_url(&store),
        None,
        Some("latest"),
        &options(),
        &quiet,
    );
    let message = result.unwrap_err().to_string();
    assert!(
        message.contains(&entry) && message.contains("checksum"),
        "{message}"
    );
    assert!(!store.join("tags").exists(), "nothing published");
}

fn walk(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                out.extend(walk(&p));
            } else {
                out.push(p.display().to_string());
            }
        }
    }
    out
}
