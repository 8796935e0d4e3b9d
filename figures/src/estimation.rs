//! The estimate against the truth (`[estimator]`, docs/SENSORS.md): each axis's estimation
//! error with the filter's own 3-sigma bounds, position on the left, attitude on the right.
//! A consistent filter keeps its errors inside the bounds nearly all the time.

use crate::{caption, captioned, time_extent, time_panel, FigureError, Pen, Series, BLUE, GREY};
use estimator::metrics::ErrorRow;
use std::path::{Path, PathBuf};

/// The figure's file name.
pub const ESTIMATION_ERRORS: &str = "estimation_errors.png";
/// Its size, px.
pub const SIZE: (u32, u32) = (1400, 1050);

const ERROR: Pen = Pen::solid(BLUE, 3);
const BOUND: Pen = Pen::dashed(GREY, 2);

/// The figure starts here, s (the start's large initial uncertainty would set the scale).
pub const FROM_S: f64 = 1.0;

/// Writes [`ESTIMATION_ERRORS`] of the `rows` from [`FROM_S`] on into `out_dir` (created if
/// missing); `title` goes into the caption (e.g. the scenario's name).
pub fn render_estimation(
    out_dir: &Path,
    rows: &[ErrorRow],
    title: &str,
) -> Result<PathBuf, FigureError> {
    std::fs::create_dir_all(out_dir).map_err(|source| FigureError::CreateDir {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let path = out_dir.join(ESTIMATION_ERRORS);
    let first = rows.partition_point(|r| r.t < FROM_S);
    let rows = if first < rows.len() {
        &rows[first..]
    } else {
        rows
    };
    crate::write_png(&path, SIZE, |root| {
        let area = captioned(
            root,
            &caption(
                &format!("Estimation error and its 3-sigma bounds from t = {FROM_S} s"),
                title,
            ),
        )?;
        let panels = area.split_evenly((3, 2));
        let t = time_extent(rows.iter().map(|r| r.t));
        let axes = [
            ("x", "mm", 1000.0, 0, false),
            ("\u{3c6}", "deg", 1.0_f64.to_degrees(), 0, true),
            ("y", "mm", 1000.0, 1, false),
            ("\u{3b8}", "deg", 1.0_f64.to_degrees(), 1, true),
            ("z", "mm", 1000.0, 2, false),
            ("\u{3c8}", "deg", 1.0_f64.to_degrees(), 2, true),
        ];
        for (panel, (name, unit, scale, i, attitude)) in panels.iter().zip(axes) {
            let pick = |r: &ErrorRow| {
                if attitude {
                    (r.attitude_error[i], r.attitude_sigma[i])
                } else {
                    (r.position_error[i], r.position_sigma[i])
                }
            };
            let series = [
                Series::of_points(&format!("error {name}"), rows.len(), ERROR, |k| {
                    (rows[k].t, pick(&rows[k]).0 * scale)
                }),
                Series::of_points("+3\u{3c3}", rows.len(), BOUND, |k| {
                    (rows[k].t, 3.0 * pick(&rows[k]).1 * scale)
                }),
                Series::of_points("-3\u{3c3}", rows.len(), BOUND, |k| {
                    (rows[k].t, -3.0 * pick(&rows[k]).1 * scale)
                }),
            ];
            let label = if attitude {
                format!("attitude {name}")
            } else {
                format!("position {name}")
            };
            time_panel(panel, &label, &format!("[{unit}]"), t.clone(), &series)?;
        }
        Ok(())
    })?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_figure_is_written_and_is_a_png_of_its_size() {
        let rows: Vec<ErrorRow> = (0..2000)
            .map(|k| {
                let t = k as f64 * 0.01;
                ErrorRow {
                    t,
                    position_error: [0.01 * t.sin(), -0.005, 0.002 * t.cos()],
                    position_sigma: [0.01, 0.01, 0.004],
                    attitude_error: [1e-3, -2e-3 * t.sin(), 5e-4],
                    attitude_sigma: [2e-3; 3],
                }
            })
            .collect();
        let dir = std::env::temp_dir().join(format!("quadsim-estimation-{}", std::process::id()));
        let path = render_estimation(&dir, &rows, "test").unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        // IHDR: width and height, big-endian, at bytes 16..24.
        let w = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
        let h = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
        assert_eq!((w, h), SIZE);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
