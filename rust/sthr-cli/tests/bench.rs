//! Smoke test of `sthr bench` on a tiny Cornell clip: the CSV has its columns, one row per run,
//! and the error against the reference shrinks as the threshold shrinks.

use std::collections::HashMap;
use std::process::Command;

/// (shape, data) of a little-endian float32 .npy file (version 1) as `sthr bench` writes it.
fn read_npy(path: &std::path::Path) -> (Vec<usize>, Vec<f32>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    assert_eq!(&bytes[..8], b"\x93NUMPY\x01\x00", "{}", path.display());
    let hlen = usize::from(u16::from_le_bytes([bytes[8], bytes[9]]));
    let header = std::str::from_utf8(&bytes[10..10 + hlen]).expect("text header");
    let dims = header
        .split('(')
        .nth(1)
        .and_then(|s| s.split(')').next())
        .expect("a shape");
    let shape = dims
        .split(',')
        .map(str::trim)
        .filter(|d| !d.is_empty())
        .map(|d| d.parse().expect("a dimension"))
        .collect();
    let data = bytes[10 + hlen..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    (shape, data)
}

fn column(header: &[&str], name: &str) -> usize {
    header
        .iter()
        .position(|h| *h == name)
        .unwrap_or_else(|| panic!("runs.csv has no column '{name}': {header:?}"))
}

#[test]
fn bench_writes_runs_and_errors_shrink_with_the_threshold() {
    let out = std::env::temp_dir().join(format!("sthr-bench-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let status = Command::new(env!("CARGO_BIN_EXE_sthr"))
        .args([
            "bench",
            "--scenes",
            "cornell",
            "--frames",
            "2",
            "--methods",
            "m2,fbf",
            "--thresholds",
            "1.0,0.1",
            "--grid",
            "2",
            "--ref-threshold",
            "0.02",
            "--ref-min-area",
            "1e-3",
            "--min-area",
            "1e-3",
            "--threads",
            "2",
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("running sthr bench");
    assert!(
        status.status.success(),
        "sthr bench failed: {}\n{}",
        String::from_utf8_lossy(&status.stdout),
        String::from_utf8_lossy(&status.stderr)
    );
    let text = std::fs::read_to_string(out.join("runs.csv")).expect("runs.csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    for name in [
        "scene",
        "method",
        "order",
        "threshold",
        "time_s",
        "peak_mem_mb",
        "elements",
        "links",
        "rays",
        "grid_l1_mean",
        "grid_l2_mean",
        "grid_l2_max",
        "flicker_mean",
        "corner_l1_mean",
        "corner_l2_mean",
        "jump_half",
    ] {
        column(&header, name);
    }
    let (m, th, e2, c2, rays) = (
        column(&header, "method"),
        column(&header, "threshold"),
        column(&header, "grid_l2_mean"),
        column(&header, "corner_l2_mean"),
        column(&header, "rays"),
    );
    let mut runs: HashMap<(String, String), (f64, f64, u64)> = HashMap::new();
    let mut n = 0;
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), header.len(), "ragged row: {line}");
        let v = |i: usize| f[i].parse::<f64>().unwrap_or(f64::NAN);
        runs.insert(
            (f[m].to_string(), f[th].to_string()),
            (v(e2), v(c2), f[rays].parse().unwrap_or(0)),
        );
        n += 1;
    }
    // The reference and 2 thresholds × 2 methods.
    assert_eq!(n, 5, "{text}");
    let reference = runs[&("reference".to_string(), "0.02".to_string())];
    assert!(reference.0 == 0.0 && reference.1 == 0.0, "{text}");
    for method in ["m2", "fbf"] {
        let coarse = runs[&(method.to_string(), "1".to_string())];
        let fine = runs[&(method.to_string(), "0.1".to_string())];
        assert!(
            coarse.2 > 0 && fine.2 > coarse.2,
            "{method}: rays {coarse:?} {fine:?}"
        );
        assert!(
            fine.0 < 0.75 * coarse.0 && fine.0 > 0.0,
            "{method}: grid L2 error must shrink with the threshold: ε=1 {} → ε=0.1 {}",
            coarse.0,
            fine.0
        );
        assert!(
            fine.1 < coarse.1,
            "{method}: corner L2 error must shrink with the threshold: {} → {}",
            coarse.1,
            fine.1
        );
    }
    let series = std::fs::read_to_string(out.join("series.csv")).expect("series.csv");
    // Header + (reference samples, reference, 4 runs) × 2 frames.
    assert_eq!(series.lines().count(), 1 + 6 * 2, "{series}");
    let _ = std::fs::remove_dir_all(&out);
}

/// `--fbf-on-reference-frames` solves the frame-by-frame runs on the strided reference's frames
/// only: frames are solved independently, so its errors and flicker are those of the full
/// frame-by-frame run on the same frames, and only the time is extrapolated.
#[test]
fn strided_frame_by_frame_measures_the_same_errors() {
    type Npy = (Vec<usize>, Vec<f32>);
    let run = |extra: &[&str], tag: &str| -> (Vec<String>, [Npy; 2]) {
        let out = std::env::temp_dir().join(format!("sthr-bench-fbf-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let status = Command::new(env!("CARGO_BIN_EXE_sthr"))
            .args([
                "bench",
                "--scenes",
                "cornell",
                "--frames",
                "8",
                "--methods",
                "fbf",
                "--thresholds",
                "0.2",
                "--grid",
                "2",
                "--ref-stride",
                "4",
                "--ref-threshold",
                "0.05",
                "--ref-min-area",
                "1e-3",
                "--min-area",
                "1e-3",
                "--out",
            ])
            .arg(&out)
            .args(extra)
            .output()
            .expect("running sthr bench");
        assert!(
            status.status.success(),
            "sthr bench failed: {}\n{}",
            String::from_utf8_lossy(&status.stdout),
            String::from_utf8_lossy(&status.stderr)
        );
        let text = std::fs::read_to_string(out.join("runs.csv")).expect("runs.csv");
        let samples = ["samples_reference_o1_0.05.npy", "samples_fbf_o1_0.2.npy"]
            .map(|f| read_npy(&out.join(f)));
        let _ = std::fs::remove_dir_all(&out);
        (text.lines().map(str::to_string).collect(), samples)
    };
    let (full, full_samples) = run(&["--save-samples"], "full");
    let (strided, strided_samples) =
        run(&["--fbf-on-reference-frames", "--save-samples"], "strided");
    // --save-samples with --ref-stride 4 on 8 frames: the reference's frames 0 and 4 only, the
    // same from the full run (picked) and from the run on those frames alone (solved).
    for (a, b) in full_samples.iter().zip(&strided_samples) {
        assert_eq!(a.0, b.0, "sample shapes");
        assert_eq!(a.0.len(), 3);
        assert_eq!((a.0[0], a.0[2]), (2, 3), "frames 0 and 4, three channels");
        let worst =
            a.1.iter()
                .zip(&b.1)
                .map(|(x, y)| (x - y).abs())
                .fold(0f32, f32::max);
        assert!(worst <= 1e-6, "full and strided samples differ by {worst}");
    }
    let any_light = full_samples[1].1.iter().any(|&v| v > 0.0);
    assert!(any_light, "the fbf samples are all zero");
    let header: Vec<&str> = full[0].split(',').collect();
    let row = |lines: &[String]| -> Vec<String> {
        let m = column(&header, "method");
        lines
            .iter()
            .find(|l| l.split(',').nth(m) == Some("fbf"))
            .expect("an fbf row")
            .split(',')
            .map(str::to_string)
            .collect()
    };
    let (a, b) = (row(&full), row(&strided));
    for name in [
        "grid_l1_mean",
        "grid_l2_mean",
        "grid_l2_max",
        "flicker_mean",
        "corner_l2_mean",
    ] {
        let i = column(&header, name);
        let (x, y): (f64, f64) = (a[i].parse().expect("number"), b[i].parse().expect("number"));
        assert!(
            (x - y).abs() <= 1e-9 * x.abs().max(1e-12),
            "{name}: full {x} vs strided {y}"
        );
    }
}

/// `--repeat 3` times each sweep run three times and reports the median; the errors (and the
/// whole hierarchy) are those of a single run, and a repeat of 0 is refused.
#[test]
fn repeated_runs_measure_the_same_errors() {
    let run = |repeat: &str| {
        let out =
            std::env::temp_dir().join(format!("sthr-bench-repeat-{repeat}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let status = Command::new(env!("CARGO_BIN_EXE_sthr"))
            .args([
                "bench",
                "--scenes",
                "cornell",
                "--frames",
                "2",
                "--methods",
                "m2",
                "--thresholds",
                "0.5",
                "--grid",
                "2",
                "--ref-threshold",
                "0.2",
                "--repeat",
                repeat,
                "--out",
            ])
            .arg(&out)
            .output()
            .expect("running sthr bench");
        (status, out)
    };
    let rows = |out: &std::path::Path| -> Vec<String> {
        let text = std::fs::read_to_string(out.join("runs.csv")).expect("runs.csv");
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().expect("header").split(',').collect();
        let keep = [
            column(&header, "elements"),
            column(&header, "links"),
            column(&header, "rays"),
            column(&header, "grid_l2_mean"),
            column(&header, "flicker_mean"),
        ];
        lines
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                keep.iter().map(|&i| f[i]).collect::<Vec<_>>().join(",")
            })
            .collect()
    };
    let (once, a) = run("1");
    let (thrice, b) = run("3");
    assert!(once.status.success() && thrice.status.success());
    assert_eq!(rows(&a), rows(&b));
    let (zero, _) = run("0");
    assert!(!zero.status.success());
    assert!(String::from_utf8_lossy(&zero.stderr).contains("--repeat"));
}
