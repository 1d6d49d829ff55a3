//! The leaderboard and the static site, end to end: built from the committed benchmark results
//! by the real binary, then loaded in a real headless browser (Chromium from Debian's
//! packages; `.ci/run` installs it): no console errors, the tables hold the result files'
//! numbers, sorting works, every image renders (issue #14).

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::{phasebench, text};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The browser: `$PHASEBENCH_CHROMIUM`, else `chromium` or `chromium-browser` on the PATH.
fn chromium() -> PathBuf {
    if let Ok(p) = std::env::var("PHASEBENCH_CHROMIUM") {
        return PathBuf::from(p);
    }
    for name in ["chromium", "chromium-browser"] {
        if let Ok(out) = Command::new("sh")
            .args(["-c", &format!("command -v {name}")])
            .output()
            && out.status.success()
        {
            return PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
        }
    }
    panic!(
        "the site's browser test needs Chromium: `apt-get install chromium` (what .ci/run does), \
         or set PHASEBENCH_CHROMIUM to a Chromium binary"
    );
}

/// Loads `url` headless; returns the DOM after the page's scripts ran, and the browser's log.
fn load(url: &str, profile: &Path) -> (String, String) {
    let out = Command::new(chromium())
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--no-first-run",
            "--disable-extensions",
            "--enable-logging=stderr",
            "--v=0",
            "--virtual-time-budget=5000",
            &format!("--user-data-dir={}", profile.display()),
            "--dump-dom",
            url,
        ])
        .output()
        .expect("chromium runs");
    assert!(
        out.status.success(),
        "chromium failed on {url}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    (
        String::from_utf8_lossy(&out.stdout).to_string(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

/// Console output of a page (errors, uncaught exceptions): lines Chromium logs as CONSOLE.
fn console(log: &str) -> Vec<&str> {
    log.lines().filter(|l| l.contains("CONSOLE")).collect()
}

fn url(p: &Path) -> String {
    format!("file://{}", p.display())
}

/// The `<tr>` rows of the table with `id`, each as its cells' `data-value`s.
fn table_values(dom: &str, id: &str) -> Vec<Vec<String>> {
    let start = dom
        .find(&format!("id=\"{id}\""))
        .unwrap_or_else(|| panic!("no table {id}"));
    let end = start + dom[start..].find("</table>").expect("table ends");
    let body = &dom[start..end];
    let body = &body[body.find("<tbody>").expect("tbody")..];
    body.split("<tr>")
        .skip(1)
        .map(|row| {
            row.split("data-value=\"")
                .skip(1)
                .map(|c| c[..c.find('"').expect("attribute ends")].to_string())
                .collect()
        })
        .collect()
}

fn fmt_value(v: f64) -> String {
    if !v.is_finite() {
        return "n/a".into();
    }
    if v.abs() >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.3}")
    }
}

#[test]
#[expect(
    clippy::too_many_lines,
    reason = "one end-to-end scenario: build the site, then every browser check in order"
)]
fn the_site_loads_in_a_headless_browser_with_the_result_files_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let site = dir.path().join("site");
    let results = root().join("lab/results/2026-12-14-world-v2");
    let models = root().join("models");
    let fixture = crate::fixture();
    let out = phasebench(&[
        "site",
        "build",
        "--results",
        results.to_str().unwrap(),
        models.to_str().unwrap(),
        "--data",
        fixture.to_str().unwrap(),
        "--resamples",
        "300",
        "--out",
        site.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out));
    let board: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(site.join("leaderboard.json")).unwrap())
            .unwrap();
    let tables = board["tables"].as_array().unwrap();
    assert!(tables.len() >= 4, "{} tables", tables.len());

    // The harness notices a page with an error: it is not blind.
    let profile = dir.path().join("profile");
    let bad = dir.path().join("bad.html");
    std::fs::write(
        &bad,
        "<html><body><script>throw new Error('deliberate')</script></body></html>",
    )
    .unwrap();
    let (_, log) = load(&url(&bad), &profile);
    assert!(
        console(&log).iter().any(|l| l.contains("deliberate")),
        "the browser log did not show the error:\n{log}"
    );

    // Every page loads without console output and with every image.
    let mut pages: Vec<PathBuf> = [
        "index.html",
        "scorecard.html",
        "figures.html",
        "datasets.html",
        "submit.html",
    ]
    .iter()
    .map(|p| site.join(p))
    .collect();
    for sub in ["embedders", "datasets"] {
        for e in std::fs::read_dir(site.join(sub)).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "html") {
                pages.push(p);
            }
        }
    }
    assert!(pages.len() >= 10, "{} pages", pages.len());
    for p in &pages {
        let (dom, log) = load(&url(p), &profile);
        assert!(
            console(&log).is_empty(),
            "{}: console output:\n{}",
            p.display(),
            console(&log).join("\n")
        );
        let images = dom.matches("<img ").count();
        let mark = format!("data-images=\"{images} loaded {images}\"");
        assert!(
            dom.contains(&mark),
            "{}: not every image loaded (want {mark}): {}",
            p.display(),
            dom.lines()
                .find(|l| l.contains("data-images"))
                .unwrap_or("no data-images mark")
        );
        assert!(
            !dom.contains("site-warning"),
            "{}: the page reports missing images",
            p.display()
        );
    }
    let (figs, _) = load(&url(&site.join("figures.html")), &profile);
    assert!(
        figs.matches("<img ").count() >= 6,
        "figures page holds {} images",
        figs.matches("<img ").count()
    );

    // The scorecard page holds the scorecard's rows, and the index links to it.
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(site.join("scorecard.json")).unwrap())
            .unwrap();
    let rows = card["rows"].as_array().unwrap();
    assert!(!rows.is_empty(), "no scorecard rows");
    let (dom, _) = load(&url(&site.join("scorecard.html")), &profile);
    assert_eq!(
        dom.matches("<td class=\"verdict").count(),
        rows.len(),
        "one verdict cell per scorecard row"
    );
    for r in rows.iter().filter(|r| r["id"] == "counting-bias") {
        assert!(dom.contains(r["verdict"].as_str().unwrap()));
        assert!(dom.contains(&fmt_value(r["value"].as_f64().unwrap())));
    }
    let (dom, _) = load(&url(&site.join("index.html")), &profile);
    assert!(
        dom.contains("href=\"scorecard.html\""),
        "the index links the scorecard"
    );

    // The tables hold the numbers of the leaderboard built from the result files.
    for t in tables {
        let id = format!("t-{}", t["id"].as_str().unwrap().replace('.', "-"));
        let rows = table_values(&dom, &id);
        let want = t["rows"].as_array().unwrap();
        assert_eq!(rows.len(), want.len(), "{id}");
        for (row, w) in rows.iter().zip(want) {
            assert_eq!(row[1], w["embedder"]["spec"].as_str().unwrap(), "{id}");
            assert_eq!(row[4], w["trials"].to_string(), "{id}");
            for (k, v) in w["values"].as_array().unwrap().iter().enumerate() {
                let value: f64 = row[5 + k].parse().unwrap();
                match v["value"].as_f64() {
                    Some(want) => assert_eq!(value, want, "{id} column {}", 5 + k),
                    None => assert!(
                        value.is_nan(),
                        "{id} column {}: undefined in the JSON",
                        5 + k
                    ),
                }
                assert!(dom.contains(&format!("<span class=\"v\">{}</span>", fmt_value(value))));
            }
            // The last column: the paired difference to rank 1 (0 for rank 1 itself, NaN where
            // a row is not paired, so that it sorts last).
            let k = 5 + w["values"].as_array().unwrap().len();
            let versus: f64 = row[k].parse().unwrap();
            match (w["rank"].as_u64(), w["versus_first"]["value"].as_f64()) {
                (Some(1), _) => assert_eq!(versus, 0.0, "{id} column {k}"),
                (_, Some(want)) => assert_eq!(versus, want, "{id} column {k}"),
                (_, None) => assert!(versus.is_nan(), "{id} column {k}: not paired"),
            }
            assert_eq!(
                row.len(),
                k + 1,
                "{id}: nothing after the paired difference"
            );
        }
    }

    // Sorting: by a metric either way (the page's own sort, as a click runs it).
    let t = tables
        .iter()
        .find(|t| t["id"] == "counting-v2")
        .expect("a counting-v2 table");
    let n = t["rows"].as_array().unwrap().len();
    for dir in ["asc", "desc"] {
        let (dom, log) = load(
            &format!("{}#sort=counting-v2:6:{dir}", url(&site.join("index.html"))),
            &profile,
        );
        assert!(console(&log).is_empty(), "{log}");
        let col: Vec<f64> = table_values(&dom, "t-counting-v2")
            .iter()
            .map(|r| r[6].parse().unwrap())
            .collect();
        assert_eq!(col.len(), n);
        let mut sorted = col.clone();
        sorted.sort_by(f64::total_cmp);
        if dir == "desc" {
            sorted.reverse();
        }
        assert_eq!(col, sorted, "mean |count error| sorted {dir}");
        assert!(
            dom.contains(&format!("data-sorted=\"6:{dir}\"")),
            "the table says how it is sorted"
        );
    }
    // By text: the embedder column, descending.
    let (dom, _) = load(
        &format!("{}#sort=counting-v2:1:desc", url(&site.join("index.html"))),
        &profile,
    );
    let names: Vec<String> = table_values(&dom, "t-counting-v2")
        .iter()
        .map(|r| r[1].to_lowercase())
        .collect();
    let mut sorted = names.clone();
    sorted.sort();
    sorted.reverse();
    assert_eq!(names, sorted);
}

#[test]
fn leaderboard_refuses_mixed_suite_versions_naming_both_files() {
    // The committed v1 and v2 results of the same suites.
    let v1 = root().join("lab/results/2026-12-14/suites/counting-v1-oracle");
    let v2 = root().join("lab/results/2026-12-14-world-v2/suites/counting-v2-oracle");
    let dir = tempfile::tempdir().unwrap();
    let out = phasebench(&[
        "leaderboard",
        "--results",
        v1.to_str().unwrap(),
        v2.to_str().unwrap(),
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let msg = text(&out);
    assert!(msg.contains("different suite versions"), "{msg}");
    assert!(
        msg.contains("counting-v1-oracle/results.parquet")
            && msg.contains("counting-v2-oracle/results.parquet"),
        "{msg}"
    );
    assert!(
        !dir.path().join("leaderboard.json").exists(),
        "nothing written"
    );
}

#[test]
fn verify_accepts_a_committed_result_file_and_names_what_is_wrong_with_a_doctored_one() {
    let file =
        root().join("lab/results/2026-12-14-world-v2/suites/counting-v2-pixels/results.parquet");
    let out = phasebench(&["leaderboard", "verify", file.to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("800 trials") && text(&out).contains("ok"),
        "{}",
        text(&out)
    );
    // A v1 file names a suite this phasebench no longer ships.
    let old = root().join("lab/results/2026-12-14/suites/counting-v1-pixels/results.parquet");
    let out = phasebench(&["leaderboard", "verify", old.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(text(&out).contains("counting-v1"), "{}", text(&out));
}

#[test]
fn result_files_written_by_pyarrow_verify_with_every_codec_and_list_naming() {
    // issue #24: the same rows rewritten by pyarrow, the tool most of the field writes Parquet
    // with: each codec, Parquet-compliant (`element`) and legacy (`item`) list naming, and
    // pyarrow's nullable columns. Each must read and verify as the original does.
    let original =
        root().join("lab/results/2026-12-16-world-v3/suites/counting-v3-pixels/results.parquet");
    let dir = tempfile::tempdir().unwrap();
    let script = format!(
        "import pyarrow.parquet as pq\n\
         t = pq.read_table({original:?})\n\
         for c in ['snappy', 'gzip', 'lz4', 'zstd', 'none']:\n\
         \x20   pq.write_table(t, {dir:?} + f'/{{c}}.parquet', compression=c)\n\
         pq.write_table(t, {dir:?} + '/legacy.parquet', use_compliant_nested_type=False)\n",
        original = original.display().to_string(),
        dir = dir.path().display().to_string(),
    );
    crate::python_pyarrow(&script);
    for name in ["snappy", "gzip", "lz4", "zstd", "none", "legacy"] {
        let file = dir.path().join(format!("{name}.parquet"));
        let out = phasebench(&["leaderboard", "verify", file.to_str().unwrap()]);
        assert!(
            out.status.success() && text(&out).contains("800 trials"),
            "{name}: {}",
            text(&out)
        );
    }
}

/// A result file with its `embedder` (and `embedder_kind`) columns replaced: what a dishonest
/// submitter sends.
fn with_embedder(from: &Path, to: &Path, spec: &str, kind: Option<&str>) {
    use arrow::array::{RecordBatch, StringArray};
    let batch = phasebench_benchmarks::results::read(from).unwrap();
    let mut columns = batch.columns().to_vec();
    let mut set = |name: &str, value: &str| {
        let i = batch.schema().index_of(name).unwrap();
        columns[i] = std::sync::Arc::new(StringArray::from(vec![value; batch.num_rows()]));
    };
    set("embedder", spec);
    if let Some(kind) = kind {
        set("embedder_kind", kind);
    }
    let doctored = RecordBatch::try_new(batch.schema(), columns).unwrap();
    phasebench_benchmarks::results::write(to, &doctored).unwrap();
}

/// `phasebench leaderboard verify FILE --rerun 2` in `cwd`, killed (and the test failed) if it
/// has not ended within a minute: a verifier that opened a FIFO the file names would hang.
fn verify_rerun_within_a_minute(file: &Path, cwd: &Path, spec: &str) -> std::process::Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_phasebench"))
        .args([
            "leaderboard",
            "verify",
            file.to_str().unwrap(),
            "--rerun",
            "2",
        ])
        .current_dir(cwd)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > std::time::Duration::from_secs(60) {
            child.kill().unwrap();
            panic!("verify of {spec:?} hung: it opened what the file names");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    child.wait_with_output().unwrap()
}

fn committed_suites() -> PathBuf {
    root().join("lab/results/2026-12-14-world-v2/suites")
}

/// Issue #47: `verify --rerun` never executes, fetches or opens what a result file names. A
/// command, a URL on a local port that listens (and would see a connection) and an absolute
/// path outside the verifier's directories, whose files are FIFOs (opening one to read blocks
/// until a writer comes, so a verifier that read them would hang and the test fail on its
/// time limit), are each refused, with the flag that re-runs it explicitly, the spec shown
/// escaped.
#[test]
fn a_rerun_never_runs_fetches_or_opens_what_a_result_file_names() {
    let dir = tempfile::tempdir().unwrap();
    let pixels = committed_suites().join("counting-v2-pixels/results.parquet");
    let trained = committed_suites().join("counting-v2-tcn-counting-64/results.parquet");
    let marker = dir.path().join("MARKER");
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    listener.set_nonblocking(true).unwrap();
    let port = listener.local_addr().unwrap().port();
    let outside = dir.path().join("outside-run");
    std::fs::create_dir_all(outside.join("checkpoints/best")).unwrap();
    for fifo in ["config.json", "checkpoints/best/model.bpk"] {
        let made = Command::new("mkfifo")
            .arg(outside.join(fifo))
            .status()
            .unwrap();
        assert!(made.success());
    }
    let (external, tcn) = ("--embedder external:CMD", "--embedder tcn:DIR|URL");
    let cases = [
        (
            &pixels,
            format!("external:touch {} && exit 1", marker.display()),
            Some("external"),
            external,
        ),
        (
            &trained,
            format!("tcn:http://127.0.0.1:{port}/run"),
            None,
            tcn,
        ),
        (&trained, format!("tcn:{}", outside.display()), None, tcn),
        (
            &pixels,
            "external:x\n\u{1b}[2J".to_string(),
            Some("external"),
            external,
        ),
    ];
    for (i, (from, spec, kind, flag)) in cases.iter().enumerate() {
        let file = dir.path().join(format!("results-{i}.parquet"));
        with_embedder(from, &file, spec, *kind);
        let out = verify_rerun_within_a_minute(&file, dir.path(), spec);
        let said = text(&out);
        assert!(!out.status.success(), "{spec:?} re-ran: {said}");
        assert!(
            said.contains(flag) && said.contains("never"),
            "{spec:?}: {said}"
        );
        assert!(
            !said.contains('\u{1b}') && !said.contains("external:x\n"),
            "the spec is shown escaped: {said:?}"
        );
        assert!(!marker.exists(), "{spec:?} ran a command");
        assert!(
            listener.accept().is_err(),
            "{spec:?} connected to the port the file names"
        );
    }
}

/// Issue #47: with the verifier's own `--embedder` the honest file verifies, one with another
/// checkpoint is refused before anything runs, and a built-in embedder the file names re-runs
/// as it is.
#[test]
fn a_rerun_runs_the_verifiers_own_embedder_with_the_files_checkpoint() {
    let pixels = committed_suites().join("counting-v2-pixels/results.parquet");
    let trained = committed_suites().join("counting-v2-tcn-counting-64/results.parquet");
    let verify = |embedder: Option<String>, file: &Path| {
        let mut args = vec![
            "leaderboard".to_string(),
            "verify".into(),
            file.display().to_string(),
            "--rerun".into(),
            "2".into(),
        ];
        if let Some(e) = embedder {
            args.extend(["--embedder".into(), e]);
        }
        phasebench(&args.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let mine = format!("tcn:{}", root().join("models/tcn-counting-64").display());
    let out = verify(Some(mine), &trained);
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("2 agree, 0 differ"), "{}", text(&out));
    let other = format!("tcn:{}", root().join("models/tcn-pouring-64").display());
    let out = verify(Some(other), &trained);
    assert!(
        !out.status.success() && text(&out).contains("another checkpoint"),
        "{}",
        text(&out)
    );
    let out = verify(None, &pixels);
    assert!(out.status.success(), "{}", text(&out));
}
