//! A parser for the small YAML subset of EuRoC / Kalibr / OpenCV calibration files: an
//! optional `%YAML` directive or `---`, `#` comments, `key: value` lines, nested blocks by
//! indentation, and flow lists `[a, b]` that may span several lines. Anything else (block lists,
//! flow mappings, block scalars, tabs in indentation) is refused with the file and line.

use std::path::Path;

use crate::{DataError, Result};

/// A value.
#[derive(Clone, Debug, PartialEq)]
pub(super) enum Node {
    /// A plain or quoted scalar (empty for `key:` with nothing below it).
    Scalar(String),
    /// A flow list of scalars.
    List(Vec<String>),
    /// A nested block of `key: value` entries.
    Map(Vec<Entry>),
}

/// A `key: value` entry with the 1-based line of its key.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Entry {
    pub(super) key: String,
    pub(super) line: usize,
    pub(super) node: Node,
}

/// The entry with `key` among `entries`, if any.
pub(super) fn find<'a>(entries: &'a [Entry], key: &str) -> Option<&'a Entry> {
    entries.iter().find(|e| e.key == key)
}

struct RawLine {
    line: usize,
    indent: usize,
    key: String,
    value: String,
}

/// Parses the document into its top-level entries.
pub(super) fn parse(text: &str, path: &Path) -> Result<Vec<Entry>> {
    let mut raw = Vec::new();
    let mut lines = text.lines().enumerate();
    while let Some((i, line)) = lines.next() {
        let line_no = i + 1;
        let content = strip_comment(line).trim_end();
        let body = content.trim_start_matches(' ');
        if body.is_empty() {
            continue;
        }
        let indent = content.len() - body.len();
        if body.starts_with('\t') {
            return Err(DataError::parse(
                path,
                line_no,
                "tab in indentation; YAML expects spaces",
            ));
        }
        if body.starts_with('%') || body == "---" {
            // A directive (`%YAML:1.0`) or the document start.
            continue;
        }
        if body == "..." {
            break;
        }
        if body.starts_with("- ") || body == "-" {
            return Err(DataError::parse(
                path,
                line_no,
                "block list items ('- item') are not supported; expected a flow list [a, b]",
            ));
        }
        let Some((key, value)) = split_key(body) else {
            return Err(DataError::parse(
                path,
                line_no,
                format!("'{body}' is not of the form 'key: value'"),
            ));
        };
        let mut value = strip_tag(value.trim()).to_string();
        if value.starts_with('[') {
            while !value.contains(']') {
                let Some((_, next)) = lines.next() else {
                    return Err(DataError::parse(
                        path,
                        line_no,
                        format!("field '{key}': list is not closed; expected ']'"),
                    ));
                };
                value.push(' ');
                value.push_str(strip_comment(next).trim());
            }
        }
        raw.push(RawLine {
            line: line_no,
            indent,
            key: unquote(key).to_string(),
            value,
        });
    }
    let mut idx = 0;
    let entries = parse_block(&raw, &mut idx, 0, path)?;
    Ok(entries)
}

fn parse_block(raw: &[RawLine], idx: &mut usize, indent: usize, path: &Path) -> Result<Vec<Entry>> {
    let mut out: Vec<Entry> = Vec::new();
    while let Some(r) = raw.get(*idx) {
        if r.indent < indent {
            break;
        }
        if r.indent > indent {
            return Err(DataError::parse(
                path,
                r.line,
                format!(
                    "unexpected indentation of '{}' ({} spaces, expected {indent})",
                    r.key, r.indent
                ),
            ));
        }
        *idx += 1;
        let node = if r.value.is_empty() {
            match raw.get(*idx) {
                Some(next) if next.indent > indent => {
                    Node::Map(parse_block(raw, idx, next.indent, path)?)
                }
                _ => Node::Scalar(String::new()),
            }
        } else if r.value.starts_with('[') {
            Node::List(parse_flow_list(&r.value, &r.key, path, r.line)?)
        } else if r.value.starts_with('{') || r.value.starts_with('|') || r.value.starts_with('>') {
            return Err(DataError::parse(
                path,
                r.line,
                format!(
                    "field '{}': flow mappings and block scalars are not supported; expected a scalar, a list [a, b] or a nested block",
                    r.key
                ),
            ));
        } else {
            Node::Scalar(unquote(&r.value).to_string())
        };
        if let Some(prev) = out.iter().find(|e| e.key == r.key) {
            return Err(DataError::parse(
                path,
                r.line,
                format!(
                    "field '{}' repeated (first on line {}); expected it once",
                    r.key, prev.line
                ),
            ));
        }
        out.push(Entry {
            key: r.key.clone(),
            line: r.line,
            node,
        });
    }
    Ok(out)
}

fn parse_flow_list(value: &str, key: &str, path: &Path, line: usize) -> Result<Vec<String>> {
    let err = |m: &str| DataError::parse(path, line, format!("field '{key}': {m}"));
    let inner = value
        .strip_prefix('[')
        .and_then(|v| v.strip_suffix(']'))
        .ok_or_else(|| err("text after the closing ']'; expected a list [a, b, ...]"))?;
    if inner.contains(['[', ']', '{', '}']) {
        return Err(err(
            "nested lists are not supported; expected a flat list [a, b, ...]",
        ));
    }
    if inner.trim().is_empty() {
        return Ok(Vec::new());
    }
    let mut items: Vec<&str> = inner.split(',').map(str::trim).collect();
    if items.last().is_some_and(|s| s.is_empty()) {
        items.pop();
    }
    if items.iter().any(|s| s.is_empty()) {
        return Err(err(
            "empty list item; expected values separated by single commas",
        ));
    }
    Ok(items.into_iter().map(|s| unquote(s).to_string()).collect())
}

/// Cuts a `#` comment: at the start of the line or after whitespace, outside quotes.
fn strip_comment(line: &str) -> &str {
    let mut quote: Option<char> = None;
    let mut prev_is_space = true;
    for (pos, c) in line.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '\'' || c == '"' => quote = Some(c),
            None if c == '#' && prev_is_space => return &line[..pos],
            None => {}
        }
        prev_is_space = c.is_whitespace();
    }
    line
}

/// Splits `key: value` at the first colon followed by a space or the end of the line.
fn split_key(body: &str) -> Option<(&str, &str)> {
    let bytes = body.as_bytes();
    let pos = body
        .char_indices()
        .find(|&(p, c)| c == ':' && bytes.get(p + 1).is_none_or(|b| b.is_ascii_whitespace()))
        .map(|(p, _)| p)?;
    let key = body[..pos].trim();
    (!key.is_empty()).then(|| (key, &body[pos + 1..]))
}

/// Drops a leading tag such as OpenCV's `!!opencv-matrix`.
fn strip_tag(value: &str) -> &str {
    if value.starts_with('!') {
        value
            .split_once(char::is_whitespace)
            .map_or("", |(_, rest)| rest.trim_start())
    } else {
        value
    }
}

fn unquote(s: &str) -> &str {
    for q in ['"', '\''] {
        if let Some(inner) = s.strip_prefix(q).and_then(|r| r.strip_suffix(q)) {
            return inner;
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_subset() {
        let text = "%YAML:1.0\n# c\na: 1 # trailing\nb: 'x # y'\nm: !!opencv-matrix\n  rows: 2\n  data: [1, 2,\n     3, 4,] # c\nl: []\nz:\n";
        let doc = parse(text, Path::new("t.yaml")).unwrap();
        assert_eq!(doc.len(), 5);
        assert_eq!(find(&doc, "a").unwrap().node, Node::Scalar("1".into()));
        assert_eq!(find(&doc, "b").unwrap().node, Node::Scalar("x # y".into()));
        let Node::Map(m) = &find(&doc, "m").unwrap().node else {
            panic!()
        };
        assert_eq!(find(m, "rows").unwrap().line, 6);
        let want: Vec<String> = ["1", "2", "3", "4"].iter().map(|s| s.to_string()).collect();
        assert_eq!(find(m, "data").unwrap().node, Node::List(want));
        assert_eq!(find(&doc, "l").unwrap().node, Node::List(vec![]));
        assert_eq!(find(&doc, "z").unwrap().node, Node::Scalar(String::new()));
    }

    #[test]
    fn rejects_what_it_does_not_understand() {
        let p = Path::new("s.yaml");
        let cases = [
            ("a: 1\n  b: 2\n", "s.yaml:2: unexpected indentation"),
            ("a: [1, 2] x\n", "s.yaml:1: field 'a': text after"),
            ("a: [1, 2\n", "s.yaml:1: field 'a': list is not closed"),
            ("a: [1,, 2]\n", "s.yaml:1: field 'a': empty list item"),
            ("a: [[1], 2]\n", "s.yaml:1: field 'a': nested"),
            ("a:\n - 1\n", "s.yaml:2: block list"),
            ("just text\n", "s.yaml:1: 'just text' is not of the form"),
            ("a: 1\na: 2\n", "s.yaml:2: field 'a' repeated"),
            ("a: {b: 1}\n", "s.yaml:1: field 'a': flow mappings"),
        ];
        for (text, want) in cases {
            let e = parse(text, p).unwrap_err().to_string();
            assert!(e.starts_with(want), "{text:?}: {e}");
        }
    }
}
