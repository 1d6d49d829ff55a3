//! The dataset commands on the committed fixture.

use phasebench_dataset::manifest::list_files;

use crate::{fixture, phasebench, phasebench_on, text};

#[test]
fn validate_passes_on_the_fixture() {
    let out = phasebench_on(&["dataset", "validate"], &fixture());
    assert!(out.status.success(), "{}", text(&out));
    let t = text(&out);
    assert!(
        t.contains(
            "ok: 0 problem(s); 192 rows, 192 images decoded, 8 files checksummed, 3 episode logs"
        ),
        "{t}"
    );

    let out = phasebench_on(&["dataset", "validate", "--json"], &fixture());
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["ok"], true);
    assert_eq!(report["rows"], 192);
}

#[test]
fn info_and_stats_describe_the_fixture() {
    let out = phasebench_on(&["dataset", "info"], &fixture());
    assert!(out.status.success(), "{}", text(&out));
    let t = text(&out);
    for expected in [
        "format       1.2",
        "task         counting",
        "phases       16",
        "image        32x32 RGB",
        "views        4: camera_0, camera_1, camera_2, camera_3 (robot)",
        "split        train: 2 episodes, 128 frames",
        "split        val: 1 episodes, 64 frames",
    ] {
        assert!(t.contains(expected), "missing {expected:?} in\n{t}");
    }
    let out = phasebench_on(&["dataset", "info", "--json"], &fixture());
    let info: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        info["splits"]["train"]["episodes"],
        serde_json::json!([0, 1])
    );

    let out = phasebench_on(&["dataset", "stats"], &fixture());
    assert!(out.status.success(), "{}", text(&out));
    let t = text(&out);
    assert!(t.contains("split train: 2 episodes, 128 frames"), "{t}");
    assert!(t.contains("      0       8       15.00"), "{t}");
    assert!(t.contains("     15       8        0.00"), "{t}");
}

/// Regenerating the fixture with the documented command reproduces it byte for byte (all but
/// the writer's git commit, which lives in info.json, the card and hence the manifest).
#[test]
fn fixture_regenerates_identically() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("regen");
    let out = phasebench_on(&["dataset", "fixture", "--out"], &out_dir);
    assert!(out.status.success(), "{}", text(&out));
    let committed = fixture();
    let files = list_files(&committed).unwrap();
    assert_eq!(files, list_files(&out_dir).unwrap());
    for file in files {
        let (a, b) = (
            std::fs::read(committed.join(&file)).unwrap(),
            std::fs::read(out_dir.join(&file)).unwrap(),
        );
        if file == "meta/info.json" {
            let strip = |bytes: &[u8]| {
                let mut v: serde_json::Value = serde_json::from_slice(bytes).unwrap();
                v.as_object_mut().unwrap().remove("provenance");
                v
            };
            assert_eq!(strip(&a), strip(&b), "{file}");
        } else if file != "README.md" {
            assert!(
                a == b,
                "{file} differs from the committed fixture; regenerate it if the change is intended (tests/fixtures/README.md)"
            );
        }
    }
}

#[test]
fn fixture_refuses_to_overwrite_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("ds");
    assert!(
        phasebench_on(&["dataset", "fixture", "--out"], &out_dir)
            .status
            .success()
    );
    let manifest = std::fs::read(out_dir.join("manifest.json")).unwrap();
    let out = phasebench_on(&["dataset", "fixture", "--seed", "3", "--out"], &out_dir);
    assert!(!out.status.success());
    let t = text(&out);
    assert!(
        t.contains("already exists") && t.contains("--force") && t.contains("ds"),
        "{t}"
    );
    assert_eq!(
        std::fs::read(out_dir.join("manifest.json")).unwrap(),
        manifest,
        "untouched"
    );
    let out = phasebench_on(
        &["dataset", "fixture", "--seed", "3", "--force", "--out"],
        &out_dir,
    );
    assert!(out.status.success(), "{}", text(&out));
    assert_ne!(
        std::fs::read(out_dir.join("manifest.json")).unwrap(),
        manifest,
        "replaced"
    );
    assert!(
        phasebench_on(&["dataset", "validate"], &out_dir)
            .status
            .success()
    );
}

#[test]
fn bad_arguments_are_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("ds");
    let out = phasebench_on(
        &["dataset", "fixture", "--resolution", "8", "--out"],
        &out_dir,
    );
    assert!(!out.status.success());
    assert!(text(&out).contains("--resolution"), "{}", text(&out));
    assert!(!out_dir.exists(), "nothing written");
    let out = phasebench_on(&["dataset", "info"], dir.path());
    assert!(!out.status.success());
    assert!(
        text(&out).contains("not a phasebench dataset"),
        "{}",
        text(&out)
    );
    assert!(!phasebench(&["dataset", "frobnicate"]).status.success());
}

#[test]
fn preview_writes_a_contact_sheet() {
    let dir = tempfile::tempdir().unwrap();
    let sheet = dir.path().join("sheet.png");
    let out = phasebench(&[
        "dataset",
        "preview",
        fixture().to_str().unwrap(),
        "--episode",
        "2",
        "--out",
        sheet.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out));
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(&sheet).unwrap(),
    ));
    let info = decoder.read_info().unwrap().info().clone();
    // 16 phases x 32 px + 17 gaps of 2 px; 4 views x 32 px + 5 gaps.
    assert_eq!(
        (info.width, info.height),
        (16 * 32 + 17 * 2, 4 * 32 + 5 * 2)
    );
    let again = phasebench(&[
        "dataset",
        "preview",
        fixture().to_str().unwrap(),
        "--out",
        sheet.to_str().unwrap(),
    ]);
    assert!(!again.status.success(), "no overwrite without --force");
}

/// The relative link targets of a Markdown text, outside fenced code blocks: `[text](target)`
/// and `![alt](target)`, without `#anchors`; web and in-page links left out.
fn markdown_links(text: &str) -> Vec<String> {
    let mut links = Vec::new();
    let mut fenced = false;
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced {
            continue;
        }
        let mut rest = line;
        while let Some(i) = rest.find("](") {
            rest = &rest[i + 2..];
            let Some(end) = rest.find(')') else { break };
            let target = rest[..end].split('#').next().unwrap_or_default();
            if !target.is_empty()
                && !target.contains("://")
                && !target.starts_with("mailto:")
                && !target.contains(' ')
            {
                links.push(target.to_string());
            }
            rest = &rest[end..];
        }
    }
    links
}

#[test]
fn every_link_in_the_docs_resolves() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut pages: Vec<std::path::PathBuf> = ["README.md", "ARCHITECTURE.md", "CODE_STYLE.md"]
        .iter()
        .map(|p| root.join(p))
        .collect();
    let mut dirs = vec![
        root.join("docs"),
        root.join("models"),
        root.join("benchmarks"),
        root.join("lab"),
        root.join("tests/fixtures"),
    ];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|e| e == "md") {
                pages.push(p);
            }
        }
    }
    assert!(pages.len() > 20, "{} pages", pages.len());
    let mut broken = Vec::new();
    for page in &pages {
        let text = std::fs::read_to_string(page).unwrap();
        for target in markdown_links(&text) {
            if !page.parent().unwrap().join(&target).exists() {
                broken.push(format!(
                    "{}: {target}",
                    page.strip_prefix(root).unwrap().display()
                ));
            }
        }
    }
    assert!(
        broken.is_empty(),
        "links that resolve to nothing:\n{}",
        broken.join("\n")
    );
    // The scanner is not blind: a page's own broken link is found.
    assert_eq!(
        markdown_links(
            "see [a](docs/a.md#x), ![b](b.png) and [web](https://x.y)\n```\n[c](c.md)\n```"
        ),
        ["docs/a.md", "b.png"]
    );
}
