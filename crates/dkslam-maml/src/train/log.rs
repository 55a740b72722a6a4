//! The run's CSV log: writing, appending and reading `log.csv` (older six-column logs included).

use super::*;

pub(super) fn write_log(path: &Path, rows: &[LogRow]) -> Result<(), TrainError> {
    let mut text = format!("{LOG_HEADER}\n");
    for r in rows {
        text.push_str(&row_line(r));
    }
    dkslam_data::write_atomic(path, text.as_bytes()).map_err(|e| TrainError::Data(e.to_string()))
}

pub(super) fn row_line(r: &LogRow) -> String {
    format!(
        "{},{:.6},{:.6},{:.6},{:.6},{:.4},{:.6}\n",
        r.step, r.terms.lp, r.terms.lwp, r.terms.ld, r.terms.total, r.seconds_per_step, r.terms.ldh
    )
}

pub(super) fn append_log(path: &Path, r: &LogRow) -> Result<(), TrainError> {
    let mut f = fs::OpenOptions::new()
        .append(true)
        .create(true)
        .open(path)
        .map_err(|e| TrainError::io(path, e))?;
    f.write_all(row_line(r).as_bytes())
        .map_err(|e| TrainError::io(path, e))
}

/// Reads a run's `log.csv` (missing file: no rows).
///
/// # Errors
/// A malformed row, with its line.
pub fn read_log(path: &Path) -> Result<Vec<LogRow>, TrainError> {
    let Ok(text) = fs::read_to_string(path) else {
        return Ok(Vec::new());
    };
    let mut rows = Vec::new();
    for (n, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let v: Vec<&str> = line.split(',').collect();
        let bad = || TrainError::Format {
            path: path.to_path_buf(),
            line: n + 1,
            message: format!("expected {LOG_HEADER}"),
        };
        // Logs from before the hardest-negative term have six columns.
        if v.len() != 6 && v.len() != 7 {
            return Err(bad());
        }
        let f = |i: usize| v[i].parse::<f64>().map_err(|_| bad());
        rows.push(LogRow {
            step: v[0].parse().map_err(|_| bad())?,
            terms: LossTerms {
                lp: f(1)? as f32,
                lwp: f(2)? as f32,
                ld: f(3)? as f32,
                total: f(4)? as f32,
                ldh: if v.len() == 7 { f(6)? as f32 } else { 0.0 },
            },
            seconds_per_step: f(5)?,
        });
    }
    Ok(rows)
}
