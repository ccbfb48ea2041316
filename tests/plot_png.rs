//! The PNG plots: files are real PNGs of the asked size, text is drawn from the embedded font,
//! and bad data (NaN, infinities, empty and flat series) is drawn around rather than panicking.

use std::path::{Path, PathBuf};

use nfft::plot::{
    save_bars_png, save_histogram_png, save_panels_png, Panel, PlotError, Series, BARS_SIZE_PX,
    HISTOGRAM_SIZE_PX,
};

fn out_dir(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("nfft-plot-{}-{test}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Decodes the file with the png crate: (width, height, RGB pixels).
fn decode(path: &Path) -> (u32, u32, Vec<u8>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(
        &bytes[..8],
        b"\x89PNG\r\n\x1a\n",
        "{}: no PNG signature",
        path.display()
    );
    let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = decoder.read_info().expect("PNG header");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("PNG image data");
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

/// Pixels that are not white.
fn inked(pixels: &[u8]) -> usize {
    pixels
        .chunks(3)
        .filter(|p| p.iter().any(|&c| c < 250))
        .count()
}

fn sine(label: &str, phase: f64) -> Series {
    Series::new(
        label,
        (0..500)
            .map(|k| {
                let t = k as f64 * 0.02;
                (t, (t + phase).sin())
            })
            .collect(),
    )
}

fn eta_panel() -> Panel {
    Panel {
        series: vec![sine("motor 1", 0.0), sine("motor 6", 1.0)],
        hlines: vec![(0.5, "ζ".into()), (-0.5, "ξ".into())],
        vspans: vec![(3.0, 6.0)],
        ..Panel::new("η̂ per motor", "time (s)", "η̂")
    }
}

#[test]
fn stacked_panels_are_a_png_of_the_asked_size() {
    let dir = out_dir("panels");
    let path = dir.join("fig5.png");
    let panels = [eta_panel(), Panel::new("empty", "t", "y")];
    save_panels_png(&path, "Fig. 5", &panels, 1000, 900).unwrap();
    let (w, h, pixels) = decode(&path);
    assert_eq!((w, h), (1000, 900));
    // Axes, lines and text: a good share of the image is drawn on, but it is not all ink.
    let ink = inked(&pixels);
    assert!(ink > 5_000 && ink < 900_000, "inked pixels {ink}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn titles_are_rendered_with_the_embedded_font() {
    let dir = out_dir("text");
    let render = |title: &str, file: &str| {
        let path = dir.join(file);
        save_panels_png(&path, title, &[Panel::new("", "", "")], 400, 300).unwrap();
        decode(&path).2
    };
    // Same layout (a title of the same height), different glyphs: only drawn text tells them
    // apart, and the title strip (the top rows) is blank without a title and inked with one.
    let alpha = render("Alpha", "alpha.png");
    let omega = render("Omega", "omega.png");
    let none = render("", "none.png");
    assert_ne!(alpha, omega, "the title text is not drawn");
    let title_strip = 400 * 3 * 24;
    assert_eq!(inked(&none[..title_strip]), 0);
    let title_ink = inked(&alpha[..title_strip]);
    assert!(title_ink > 50, "title drew {title_ink} inked pixels");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn shaded_spans_and_threshold_lines_are_drawn() {
    let dir = out_dir("spans");
    let plain = Panel {
        hlines: vec![],
        vspans: vec![],
        ..eta_panel()
    };
    let a = dir.join("plain.png");
    let b = dir.join("marked.png");
    save_panels_png(&a, "", &[plain], 600, 400).unwrap();
    save_panels_png(&b, "", &[eta_panel()], 600, 400).unwrap();
    let (pa, pb) = (decode(&a).2, decode(&b).2);
    // The failure-window shade is a pale red the plain figure does not contain.
    let shaded = |p: &[u8]| {
        p.chunks(3)
            .filter(|c| c[0] > 240 && c[1] > 200 && c[1] < 235 && c[2] > 200 && c[2] < 235)
            .count()
    };
    assert_eq!(shaded(&pa), 0);
    assert!(shaded(&pb) > 10_000, "shaded pixels {}", shaded(&pb));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn nan_infinite_empty_and_flat_data_do_not_panic() {
    let dir = out_dir("nan");
    let bad = Panel {
        series: vec![
            Series::new(
                "nan",
                vec![(0.0, f64::NAN), (1.0, 1.0), (2.0, f64::NAN), (3.0, 2.0)],
            ),
            Series::new("inf", vec![(f64::INFINITY, 1.0), (1.0, f64::NEG_INFINITY)]),
            Series::new("empty", vec![]),
            Series::new("", vec![(5.0, 5.0)]),
        ],
        y_range: Some((f64::NAN, 1.0)),
        hlines: vec![(f64::NAN, "nan line".into())],
        vspans: vec![(f64::NAN, 1.0), (2.0, 1.0)],
        ..Panel::new("bad", "x", "y")
    };
    let flat = Panel {
        series: vec![Series::new("flat", vec![(1.0, 3.0), (1.0, 3.0)])],
        ..Panel::new("flat", "x", "y")
    };
    let clamped = Panel {
        series: vec![Series::new("big", vec![(0.0, -1e300), (1.0, 1e300)])],
        y_range: Some((0.0, 1.0)),
        ..Panel::new("clamped", "x", "y")
    };
    let path = dir.join("bad.png");
    save_panels_png(&path, "bad data", &[bad, flat, clamped], 500, 600).unwrap();
    assert_eq!(decode(&path).0, 500);
    save_panels_png(&path, "no panels", &[], 300, 200).unwrap();
    assert_eq!(decode(&path).1, 200);

    let hist = dir.join("hist.png");
    save_histogram_png(&hist, "h", "x", &[f64::NAN, 1.0, 1.0, f64::INFINITY], 0).unwrap();
    save_histogram_png(&hist, "h", "x", &[], 10).unwrap();
    assert_eq!((decode(&hist).0, decode(&hist).1), HISTOGRAM_SIZE_PX);

    let bars = dir.join("bars.png");
    let groups = vec![
        (
            "roll".to_string(),
            vec![
                ("nfft".to_string(), f64::NAN),
                ("baseline".to_string(), -2.0),
            ],
        ),
        ("pitch".to_string(), vec![]),
    ];
    save_bars_png(&bars, "b", "deg", &groups).unwrap();
    save_bars_png(&bars, "b", "deg", &[]).unwrap();
    assert_eq!((decode(&bars).0, decode(&bars).1), BARS_SIZE_PX);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn histogram_bars_grow_with_the_data() {
    let dir = out_dir("hist");
    let few = dir.join("few.png");
    let many = dir.join("many.png");
    let values: Vec<f64> = (0..200).map(|k| (k as f64 * 0.37).sin()).collect();
    save_histogram_png(&few, "isolation", "s", &values[..1], 20).unwrap();
    save_histogram_png(&many, "isolation", "s", &values, 20).unwrap();
    let blue = |p: &[u8]| p.chunks(3).filter(|c| c[2] > 150 && c[0] < 100).count();
    let (pf, pm) = (decode(&few).2, decode(&many).2);
    // One value fills its bin to the top (the y axis is scaled to the highest bin); twenty bins
    // of a spread sample cover more of the chart than one bin does.
    assert!(blue(&pm) > 2 * blue(&pf), "{} vs {}", blue(&pm), blue(&pf));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn grouped_bars_draw_one_colour_per_bar_label() {
    let dir = out_dir("bars");
    let path = dir.join("table1.png");
    let groups: Vec<(String, Vec<(String, f64)>)> = ["roll", "pitch", "yaw"]
        .iter()
        .map(|axis| {
            (
                axis.to_string(),
                vec![("nfft".to_string(), 3.0), ("baseline".to_string(), 9.0)],
            )
        })
        .collect();
    save_bars_png(&path, "peak attitude error", "deg", &groups).unwrap();
    let (_, _, p) = decode(&path);
    let count = |rgb: (u8, u8, u8)| p.chunks(3).filter(|c| (c[0], c[1], c[2]) == rgb).count();
    let first = count((31, 119, 180));
    let second = count((255, 127, 14));
    // Baseline bars are three times as tall as nfft's and equally wide.
    assert!(first > 1_000, "nfft bar pixels {first}");
    let ratio = second as f64 / first as f64;
    assert!((2.5..3.5).contains(&ratio), "bar area ratio {ratio}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn errors_name_the_file() {
    let dir = out_dir("errors");
    let path = dir.join("tiny.png");
    let e = save_panels_png(&path, "", &[], 10, 10).unwrap_err();
    assert!(matches!(e, PlotError::Size { .. }));
    assert!(e.to_string().contains("tiny.png"), "{e}");
    let missing = dir.join("no-such-folder").join("x.png");
    let e = save_panels_png(&missing, "", &[eta_panel()], 400, 300).unwrap_err();
    assert!(e.to_string().contains("no-such-folder"), "{e}");
    assert!(!missing.exists());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn replay_out_writes_the_estimate_log_and_its_three_plots() {
    let dir = out_dir("replay");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_nfft"))
        .args([
            "replay",
            "--tlog",
            "tests/data/sitl/hover-m1-dead.tlog",
            "--vehicle",
            "params/sitl-octa.toml",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for name in ["eta.png", "allocation.png", "residual_force.png"] {
        let (w, h, pixels) = decode(&dir.join(name));
        assert_eq!(w, nfft::run::estimate_plots::FIGURE_WIDTH_PX, "{name}");
        assert!(h > 700 && inked(&pixels) > 20_000, "{name}: {h} px high");
    }
    let csv = std::fs::read_to_string(dir.join("estimates.csv")).unwrap();
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    assert_eq!(header, nfft::run::estimate_log::csv_header(8));
    let cols: Vec<&str> = header.split(',').collect();
    let at = |name: &str| cols.iter().position(|c| *c == name).unwrap();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!(rows.len() > 1000, "{} rows", rows.len());
    // The dead motor 1 is identified: a row allocates for it and the mixer in effect moves
    // away from the nominal one (row 0); once motor 1 is cleared it is the nominal one again.
    let k = rows
        .iter()
        .position(|r| {
            r[at("allocation")] == "applied" || r[at("allocation")].starts_with("dropped_")
        })
        .expect("an allocation for the failure");
    let eta_1: f64 = rows[k][at("eta_1")].parse().unwrap();
    assert!(eta_1 < 0.45, "η̂1 {eta_1} at the allocation");
    let factors = |r: &[&str]| -> Vec<f64> {
        (at("roll_1")..at("estimator_us"))
            .map(|c| r[c].parse().unwrap())
            .collect()
    };
    let change = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    };
    let nominal = factors(&rows[0]);
    assert!(
        change(&factors(&rows[k]), &nominal) > 0.1,
        "the failure mixer equals the nominal one"
    );
    let back = rows[k..]
        .iter()
        .position(|r| r[at("allocation")] == "nominal")
        .expect("motor 1 cleared")
        + k;
    assert!(change(&factors(&rows[back]), &nominal) < 1e-3);
    assert!(rows[k][at("allocation_us")].parse::<f64>().unwrap() > 0.0);
    std::fs::remove_dir_all(dir).unwrap();
}
