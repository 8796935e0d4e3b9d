//! The fleet scale figure of `bench/scripts/fleet-scale.sh`: the round trip (p99 and max) and
//! the deadline misses (all, and the loop's own) of a real-time run against the fleet size N,
//! from the script's `table.csv`.

use crate::{
    captioned, chart_builder, draw_lines, panel_with_strip, styled_mesh, text_style, Area,
    BoxError, Extent, FigureError, Pen, Swatch, AXIS_DESC_PX, BLUE, GREY, ORANGE, RED, TICKS,
    TICK_PX,
};
use plotters::prelude::*;
use std::path::Path;

/// One fleet size's row of the table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScaleRow {
    pub vehicles: f64,
    pub rtt_p99_us: Option<f64>,
    pub rtt_max_us: Option<f64>,
    pub misses: Option<f64>,
    pub loop_misses: Option<f64>,
}

/// Errors of reading the table.
#[derive(Debug, thiserror::Error)]
pub enum ScaleError {
    #[error("{path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: the header has no column {column:?}")]
    Column { path: String, column: &'static str },
    #[error(transparent)]
    Figure(#[from] FigureError),
}

/// The rows of `table.csv` (columns by name; an empty cell is absent).
pub fn read_table(path: &Path) -> Result<Vec<ScaleRow>, ScaleError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| ScaleError::Read {
        path: name.clone(),
        source,
    })?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |column: &'static str| {
        header
            .iter()
            .position(|h| *h == column)
            .ok_or(ScaleError::Column {
                path: name.clone(),
                column,
            })
    };
    let (n, p99, max, misses, loops) = (
        col("N")?,
        col("rtt_p99_us")?,
        col("rtt_max_us")?,
        col("misses")?,
        col("loop_misses")?,
    );
    Ok(lines
        .filter(|l| !l.trim().is_empty())
        .filter_map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            let get = |i: usize| cells.get(i).and_then(|c| c.parse::<f64>().ok());
            Some(ScaleRow {
                vehicles: get(n)?,
                rtt_p99_us: get(p99),
                rtt_max_us: get(max),
                misses: get(misses),
                loop_misses: get(loops),
            })
        })
        .collect())
}

/// Draws the figure into `out` (a PNG).
pub fn render(rows: &[ScaleRow], out: &Path) -> Result<(), ScaleError> {
    crate::write_png(out, crate::SIZE, |root| draw(root, rows))?;
    Ok(())
}

fn series(rows: &[ScaleRow], value: impl Fn(&ScaleRow) -> Option<f64>) -> Vec<(f64, f64)> {
    rows.iter()
        .filter_map(|r| value(r).map(|v| (r.vehicles, v)))
        .collect()
}

fn draw(root: &Area, rows: &[ScaleRow]) -> Result<(), BoxError> {
    let area = captioned(
        root,
        "Fleet scale: one real-time run per fleet size N (bench/scripts/fleet-scale.sh)",
    )?;
    let panels = area.split_evenly((1, 2));
    let mut n = Extent::EMPTY;
    for r in rows {
        n.include(r.vehicles);
    }
    let x = n.log_range(1.5, 1.0..1000.0);
    let dots = |chart: &mut ChartContext<'_, BitMapBackend<'_>, _>,
                line: &[(f64, f64)],
                colour: RGBColor|
     -> Result<(), BoxError> {
        chart.draw_series(line.iter().map(|&p| Circle::new(p, 5, colour.filled())))?;
        Ok(())
    };
    // Round trip.
    let p99_pen = Pen {
        colour: BLUE,
        width: 3,
        dashed: false,
    };
    let max_pen = Pen {
        colour: ORANGE,
        width: 2,
        dashed: true,
    };
    let p99 = series(rows, |r| r.rtt_p99_us.filter(|v| *v > 0.0));
    let max = series(rows, |r| r.rtt_max_us.filter(|v| *v > 0.0));
    let mut e = Extent::EMPTY;
    for &(_, v) in p99.iter().chain(&max) {
        e.include(v);
    }
    let strip = panel_with_strip(
        &panels[0],
        "round trip state -> command [us]",
        &[
            ("p99".to_string(), Swatch::Line(p99_pen)),
            ("max".to_string(), Swatch::Line(max_pen)),
        ],
    )?;
    let mut chart = chart_builder(&strip).build_cartesian_2d(
        x.clone().log_scale(),
        e.log_range(2.0, 1.0..10_000.0).log_scale(),
    )?;
    styled_mesh!(chart, "vehicles N", "us")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .draw()?;
    draw_lines(&mut chart, std::slice::from_ref(&max), max_pen)?;
    draw_lines(&mut chart, std::slice::from_ref(&p99), p99_pen)?;
    dots(&mut chart, &p99, BLUE)?;
    // Misses, plotted as 1 + misses on a log axis so that zero shows.
    let all_pen = Pen {
        colour: RED,
        width: 3,
        dashed: false,
    };
    let loop_pen = Pen {
        colour: BLUE,
        width: 2,
        dashed: true,
    };
    let all = series(rows, |r| r.misses.map(|m| m + 1.0));
    let loops = series(rows, |r| r.loop_misses.map(|m| m + 1.0));
    let mut e = Extent::EMPTY;
    for &(_, v) in all.iter().chain(&loops) {
        e.include(v);
    }
    let strip = panel_with_strip(
        &panels[1],
        "deadline misses + 1 (0 misses is 1)",
        &[
            ("all kinds".to_string(), Swatch::Line(all_pen)),
            ("loop's own".to_string(), Swatch::Line(loop_pen)),
        ],
    )?;
    let hi = if e.is_empty() { 10.0 } else { e.hi.max(10.0) };
    let mut chart =
        chart_builder(&strip).build_cartesian_2d(x.log_scale(), (0.8..hi * 2.0).log_scale())?;
    styled_mesh!(chart, "vehicles N", "misses + 1")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .y_labels(TICKS)
        .draw()?;
    draw_lines(&mut chart, std::slice::from_ref(&all), all_pen)?;
    draw_lines(&mut chart, std::slice::from_ref(&loops), loop_pen)?;
    dots(&mut chart, &all, RED)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_is_read_by_column_name_and_drawn() {
        let dir = std::env::temp_dir().join(format!("quadsim-scale-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let csv = dir.join("table.csv");
        std::fs::write(
            &csv,
            "N,rt_status,misses,loop_misses,rtt_p99_us,rtt_max_us\n1,0,0,0,45.1,900\n1000,0,12,0,310.5,9000\n2000,1,,,,\n",
        )
        .unwrap();
        let rows = read_table(&csv).unwrap();
        assert_eq!(rows.len(), 3);
        assert_eq!(rows[1].rtt_p99_us, Some(310.5));
        assert_eq!(rows[2].misses, None);
        let png = dir.join("scale.png");
        render(&rows, &png).unwrap();
        assert!(std::fs::metadata(&png).unwrap().len() > 10_000);
        std::fs::write(&csv, "N,x\n1,2\n").unwrap();
        assert!(matches!(
            read_table(&csv),
            Err(ScaleError::Column {
                column: "rtt_p99_us",
                ..
            })
        ));
    }
}
