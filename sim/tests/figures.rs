//! The flight figures: rendered from a real in-process run of the paper's scenario, checked as
//! PNG files (signature, IHDR size) and against a render of empty data (not blank).

use figures::{self, FigureData, FigureError, LatencyCurve, Tree, FIGURES};
use shared_types::config::Scenario;
use shared_types::trajectory::Row;
use sim::ClosedLoop;
use std::path::{Path, PathBuf};

/// A fresh folder under target/tmp for one test.
fn out_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("figures")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// The paper's scenario run in process: rows, trees and the dense reference path.
fn paper_run() -> (Vec<Row>, Vec<Tree>, Vec<[f64; 2]>) {
    let scenario = Scenario::paper();
    let mut sim = ClosedLoop::new(&scenario).expect("paper scenario");
    let mut rows = Vec::new();
    sim.run(|v| rows.push(*v.row)).expect("run");
    let trees = sim
        .planner()
        .geometry()
        .trees
        .iter()
        .map(Tree::from)
        .collect();
    let n = (scenario.run.duration / 0.01).round() as usize;
    let path = (0..=n)
        .map(|k| sim.planner().slalom().planar_position(k as f64 * 0.01))
        .collect();
    (rows, trees, path)
}

/// Synthetic HdrHistogram-like curves: (p, us) with p = 1 - 10^(-k/20) up to 99.999 %.
fn latency_curves() -> Vec<LatencyCurve> {
    let curve = |name: &str, base: f64, tail: f64| LatencyCurve {
        name: name.to_string(),
        points: (0..=100)
            .map(|k| {
                let p = 1.0 - 10f64.powf(-f64::from(k) / 20.0);
                let nines = -(1.0 - p).log10();
                (p, base * (1.0 + tail * nines.powf(2.5)))
            })
            .collect(),
    };
    vec![
        curve("plant step", 3.0, 0.4),
        curve("controller compute", 8.0, 0.25),
        curve("tick round trip", 40.0, 0.6),
    ]
}

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];

/// Checks the PNG signature, the IHDR chunk (the first one) and the IEND chunk (the last) by
/// hand; returns (width, height) and the file size.
fn png_size(path: &Path) -> ((u32, u32), u64) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(bytes.len() > 33, "{} is too short", path.display());
    assert_eq!(bytes[..8], PNG_SIGNATURE, "{} is not a PNG", path.display());
    assert_eq!(&bytes[8..12], &13u32.to_be_bytes(), "IHDR length");
    assert_eq!(&bytes[12..16], b"IHDR", "{}: first chunk", path.display());
    let iend = [0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xae, 0x42, 0x60, 0x82];
    assert_eq!(
        bytes[bytes.len() - 12..],
        iend,
        "{}: IEND last",
        path.display()
    );
    let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
    ((be(16), be(20)), bytes.len() as u64)
}

fn expected_size(name: &str) -> (u32, u32) {
    FIGURES.iter().find(|(n, _)| *n == name).unwrap().1
}

/// Renders `data` into `dir` and returns (file name, file size) for every file, after checking
/// each is a PNG of the size `FIGURES` lists.
fn render_checked(dir: &Path, data: &FigureData) -> Vec<(String, u64)> {
    let written = figures::render_all(dir, data).expect("render");
    written
        .iter()
        .map(|path| {
            assert!(path.starts_with(dir));
            let name = path.file_name().unwrap().to_str().unwrap().to_string();
            let (dims, len) = png_size(path);
            assert_eq!(dims, expected_size(&name), "{name}");
            (name, len)
        })
        .collect()
}

#[test]
fn paper_run_renders_every_figure_and_none_is_blank() {
    let (rows, trees, path) = paper_run();
    assert_eq!(rows.len(), 40_000);
    assert!(!trees.is_empty());
    let latencies = latency_curves();
    let data = FigureData {
        rows: &rows,
        trees: &trees,
        path: &path,
        latencies: &latencies,
        title: "paper scenario (in-process)",
    };
    let dir = out_dir("paper");
    let full = render_checked(&dir, &data);
    let names: Vec<&str> = full.iter().map(|(n, _)| n.as_str()).collect();
    let all: Vec<&str> = FIGURES.iter().map(|(n, _)| *n).collect();
    assert_eq!(names, all, "every figure, in order");
    for name in &all {
        assert!(dir.join(name).is_file(), "{name}");
    }

    // The same figures with no data at all: empty axes (and no latency figure).
    let empty = FigureData {
        rows: &[],
        trees: &[],
        path: &[],
        latencies: &[],
        title: "paper scenario (in-process)",
    };
    let blank = render_checked(&out_dir("paper-empty"), &empty);
    assert_eq!(
        blank.len(),
        4,
        "no latency figure without curves: {blank:?}"
    );
    // The empty latency plot for comparison: curves without usable points.
    let no_points = [LatencyCurve {
        name: "plant step".into(),
        points: vec![(f64::NAN, 1.0), (1.0, 5.0), (0.5, -1.0)],
    }];
    let blank_latency = render_checked(
        &out_dir("paper-empty-latency"),
        &FigureData {
            latencies: &no_points,
            ..empty
        },
    );
    let blank: Vec<_> = blank
        .into_iter()
        .chain(blank_latency.last().cloned())
        .collect();
    for ((name, with_data), (blank_name, without)) in full.iter().zip(&blank) {
        assert_eq!(name, blank_name);
        // Lines and fills compress worse than an empty grid.
        assert!(
            with_data > without,
            "{name}: {with_data} bytes with data, {without} bytes without"
        );
    }

    // Pixel level (the in-memory render is what the files encode): the data lines are the only
    // saturated colours besides the legend swatches, which both renders share.
    for (name, _) in FIGURES {
        let with_data = figures::render_rgb(name, &data).unwrap().unwrap();
        let without = figures::render_rgb(
            name,
            &FigureData {
                latencies: &no_points,
                ..empty
            },
        )
        .unwrap()
        .unwrap();
        assert_eq!(with_data.size, expected_size(name));
        let (lines, legend) = (coloured_pixels(&with_data), coloured_pixels(&without));
        assert!(
            lines > legend + 5_000,
            "{name}: {lines} coloured pixels with data, {legend} without"
        );
    }
    assert!(figures::render_rgb(figures::LATENCY_PERCENTILES, &empty)
        .unwrap()
        .is_none());
    assert!(figures::render_rgb("nope.png", &data).unwrap().is_none());
}

/// Pixels of a saturated colour (not white, grey or black).
fn coloured_pixels(img: &figures::RgbImage) -> usize {
    img.pixels
        .chunks_exact(3)
        .filter(|p| p.iter().max().unwrap() - p.iter().min().unwrap() > 60)
        .count()
}

#[test]
fn rows_reference_stands_in_for_a_missing_path() {
    let (rows, trees, _) = paper_run();
    let data = FigureData {
        rows: &rows,
        trees: &trees,
        path: &[],
        latencies: &[],
        title: "",
    };
    let files = render_checked(&out_dir("no-path"), &data);
    assert_eq!(files.len(), 4);
}

#[test]
fn non_finite_values_do_not_panic() {
    // A synthetic flight with NaN and infinities sprinkled over every field, a stretch of
    // entirely non-finite rows, a NaN tree and NaN latency points.
    let rows: Vec<Row> = (0..20_000)
        .map(|k| {
            let t = k as f64 * 1e-3;
            let bad = |m: usize| match k % m {
                0 => f64::NAN,
                1 => f64::INFINITY,
                _ => 1.0,
            };
            let mut r = Row {
                t: t * bad(997),
                position: [
                    0.5 * t * bad(13),
                    t.sin() * bad(17),
                    1.0 - (-t).exp() * bad(19),
                ],
                euler: [0.0, 0.0, 0.1 * t.cos() * bad(23)],
                reference: [0.5 * t, t.sin(), 1.0 * bad(29), 0.0],
                u: [1.0; 4],
            };
            if (5_000..6_000).contains(&k) {
                r.position = [f64::NAN; 3];
                r.euler = [f64::NEG_INFINITY; 3];
                r.reference = [f64::NAN; 4];
            }
            r
        })
        .collect();
    let trees = [
        Tree {
            centre: [2.0, 0.0],
            size: [0.75, 0.85],
        },
        Tree {
            centre: [f64::NAN, 0.0],
            size: [0.5, 0.5],
        },
        Tree {
            centre: [6.0, 0.0],
            size: [f64::INFINITY, 0.85],
        },
    ];
    let path = [
        [0.0, 0.0],
        [f64::NAN, 1.0],
        [1.0, f64::INFINITY],
        [2.0, 2.0],
    ];
    let latencies = [
        LatencyCurve {
            name: "nan".into(),
            points: vec![(0.5, f64::NAN), (f64::NAN, 3.0), (0.9, 0.0), (0.99, 7.0)],
        },
        LatencyCurve {
            name: "empty".into(),
            points: vec![],
        },
    ];
    let data = FigureData {
        rows: &rows,
        trees: &trees,
        path: &path,
        latencies: &latencies,
        title: "NaN",
    };
    let files = render_checked(&out_dir("nan"), &data);
    assert_eq!(files.len(), 5);

    // Every row non-finite, and a single row: still figures, no panic.
    let nan_rows = vec![
        Row {
            t: f64::NAN,
            position: [f64::NAN; 3],
            euler: [f64::NAN; 3],
            reference: [f64::NAN; 4],
            u: [f64::NAN; 4],
        };
        10
    ];
    render_checked(
        &out_dir("all-nan"),
        &FigureData {
            rows: &nan_rows,
            ..data
        },
    );
    render_checked(
        &out_dir("one-row"),
        &FigureData {
            rows: &rows[..1],
            ..data
        },
    );
}

#[test]
fn long_runs_are_decimated() {
    // 10 minutes at 1 kHz; each series is drawn with a few thousand points at most.
    let rows: Vec<Row> = (0..600_000)
        .map(|k| {
            let t = k as f64 * 1e-3;
            Row {
                t,
                position: [
                    0.5 * t,
                    4.25 * (0.25 * std::f64::consts::PI * 0.5 * t).sin(),
                    1.0,
                ],
                euler: [0.0, 0.0, 0.0],
                reference: [
                    0.5 * t,
                    4.25 * (0.25 * std::f64::consts::PI * 0.5 * t).sin(),
                    1.0,
                    0.0,
                ],
                u: [0.0; 4],
            }
        })
        .collect();
    let start = std::time::Instant::now();
    let files = render_checked(
        &out_dir("long"),
        &FigureData {
            rows: &rows,
            trees: &[],
            path: &[],
            latencies: &[],
            title: "10 min",
        },
    );
    assert_eq!(files.len(), 4);
    eprintln!("10 min of rows rendered in {:?}", start.elapsed());
}

#[test]
fn unusable_folder_is_a_typed_error_naming_the_path() {
    let dir = out_dir("not-a-folder");
    std::fs::create_dir_all(dir.parent().unwrap()).unwrap();
    std::fs::write(&dir, b"a file").unwrap();
    let data = FigureData {
        rows: &[],
        trees: &[],
        path: &[],
        latencies: &[],
        title: "",
    };
    let err = figures::render_all(&dir, &data).unwrap_err();
    assert!(matches!(err, FigureError::CreateDir { .. }), "{err:?}");
    assert!(
        err.to_string().contains(&dir.display().to_string()),
        "{err}"
    );
    std::fs::remove_file(&dir).unwrap();
}

#[test]
fn many_latency_curves_wrap_the_legend() {
    let base = latency_curves();
    let curves: Vec<LatencyCurve> = (0..12)
        .map(|k| LatencyCurve {
            name: format!("{} #{k} (a rather long legend entry)", base[k % 3].name),
            points: base[k % 3]
                .points
                .iter()
                .map(|&(p, v)| (p, v * (1.0 + 0.15 * k as f64)))
                .collect(),
        })
        .collect();
    let data = FigureData {
        rows: &[],
        trees: &[],
        path: &[],
        latencies: &curves,
        title: "12 curves",
    };
    let files = render_checked(&out_dir("many-curves"), &data);
    assert_eq!(files.last().unwrap().0, figures::LATENCY_PERCENTILES);
}
