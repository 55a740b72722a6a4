//! File formats: BAL problems ([`read_bal`], [`write_bal`]) and g2o / GTSAM pose graphs
//! ([`read_pose_graph`]).
//!
//! Readers report the file and line of the first problem; writers write to a temporary file
//! next to the target and rename it, so a failed write never leaves a half-written file where a
//! good one was.

mod bal;
mod g2o;

pub use bal::{parse_bal, read_bal, write_bal};
pub use g2o::{parse_pose_graph, read_pose_graph, LoadedPoseGraph};

use std::path::Path;

use crate::error::{BaError, Result};

/// Whitespace-separated tokens with their 1-based line numbers.
pub(crate) struct Tokens<'a> {
    path: &'a Path,
    lines: std::iter::Enumerate<std::str::Lines<'a>>,
    current: std::str::SplitWhitespace<'a>,
    line: usize,
}

impl<'a> Tokens<'a> {
    pub(crate) fn new(text: &'a str, path: &'a Path) -> Self {
        Self {
            path,
            lines: text.lines().enumerate(),
            current: "".split_whitespace(),
            line: 0,
        }
    }

    pub(crate) fn error(&self, message: impl Into<String>) -> BaError {
        BaError::Parse {
            path: self.path.to_path_buf(),
            line: self.line.max(1),
            message: message.into(),
        }
    }

    pub(crate) fn next_token(&mut self, what: &str) -> Result<&'a str> {
        loop {
            if let Some(t) = self.current.next() {
                return Ok(t);
            }
            match self.lines.next() {
                Some((i, l)) => {
                    self.line = i + 1;
                    self.current = l.split_whitespace();
                }
                None => {
                    return Err(self.error(format!("unexpected end of file, expected {what}")));
                }
            }
        }
    }

    pub(crate) fn f64(&mut self, what: &str) -> Result<f64> {
        let t = self.next_token(what)?;
        match t.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(self.error(format!("expected {what} (a finite number), found `{t}`"))),
        }
    }

    pub(crate) fn usize(&mut self, what: &str) -> Result<usize> {
        let t = self.next_token(what)?;
        t.parse::<usize>().map_err(|_| {
            self.error(format!(
                "expected {what} (a non-negative integer), found `{t}`"
            ))
        })
    }

    /// True when only whitespace remains.
    pub(crate) fn at_end(&mut self) -> bool {
        loop {
            if self.current.clone().next().is_some() {
                return false;
            }
            match self.lines.next() {
                Some((i, l)) => {
                    self.line = i + 1;
                    self.current = l.split_whitespace();
                }
                None => return true,
            }
        }
    }
}

pub(crate) fn read_text(path: &Path) -> Result<String> {
    Ok(dkslam_base::fs::read_to_string(path)?)
}

/// Writes `contents` to `path` atomically ([`dkslam_base::fs::write_atomic`]).
pub(crate) fn write_atomically(path: &Path, contents: &[u8]) -> Result<()> {
    Ok(dkslam_base::fs::write_atomic(path, contents)?)
}
