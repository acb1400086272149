//! Reading JSON files with errors that name the file, the field (`scenes[2].kept.good`) and
//! the line and column: serde_json reports only the position, so the key path is recovered by
//! scanning the text up to it.

use crate::error::{Error, Result};
use serde::de::DeserializeOwned;
use std::path::Path;

/// Parses the JSON `text` read from `path` into `T`; an error names the file, the field path
/// and the position.
pub fn from_str<T: DeserializeOwned>(text: &str, path: &Path) -> Result<T> {
    serde_json::from_str(text).map_err(|e| error(text.as_bytes(), path, &e))
}

/// [`from_str`] over bytes (which need not be UTF-8 up to the error).
pub fn from_slice<T: DeserializeOwned>(bytes: &[u8], path: &Path) -> Result<T> {
    serde_json::from_slice(bytes).map_err(|e| error(bytes, path, &e))
}

/// The error for `e` in `bytes` read from `path`, with the field path where it has one.
pub fn error(bytes: &[u8], path: &Path, e: &serde_json::Error) -> Error {
    Error::parse(path, message(bytes, e))
}

/// `e` in `bytes` as a message that starts with the field path (`field `a.b`: …`) where the
/// error lies inside an object or array.
pub fn message(bytes: &[u8], e: &serde_json::Error) -> String {
    match field_at(bytes, offset(bytes, e.line(), e.column())) {
        Some(field) => format!("field `{field}`: {e}"),
        None => e.to_string(),
    }
}

/// The byte offset just past line `line`, column `column` (both 1-based, as serde_json counts).
fn offset(bytes: &[u8], line: usize, column: usize) -> usize {
    let mut start = 0;
    for _ in 1..line {
        match bytes[start..].iter().position(|&b| b == b'\n') {
            Some(n) => start += n + 1,
            None => return bytes.len(),
        }
    }
    (start + column).min(bytes.len())
}

/// One open container while scanning: an object with the key last read, or an array index.
enum Open {
    Object(Option<String>),
    Array(usize),
}

/// The key path (`a.b[3].c`) of the value being read at byte `end` of `bytes`, `None` at the
/// top level.
fn field_at(bytes: &[u8], end: usize) -> Option<String> {
    let mut stack: Vec<Open> = Vec::new();
    let mut want_key = false;
    let mut i = 0;
    while i < end {
        match bytes[i] {
            b'"' => {
                let start = i + 1;
                i += 1;
                while i < bytes.len() && bytes[i] != b'"' {
                    i += if bytes[i] == b'\\' { 2 } else { 1 };
                }
                if want_key {
                    if let Some(Open::Object(key)) = stack.last_mut() {
                        let raw = &bytes[start..i.min(bytes.len())];
                        *key = Some(String::from_utf8_lossy(raw).into_owned());
                    }
                    want_key = false;
                }
            }
            b'{' => {
                stack.push(Open::Object(None));
                want_key = true;
            }
            b'[' => stack.push(Open::Array(0)),
            b'}' | b']' => {
                stack.pop();
            }
            b',' => match stack.last_mut() {
                Some(Open::Array(n)) => *n += 1,
                Some(Open::Object(_)) => want_key = true,
                None => {}
            },
            _ => {}
        }
        i += 1;
    }
    let mut out = String::new();
    for o in &stack {
        match o {
            Open::Object(Some(k)) => {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(k);
            }
            Open::Object(None) => {}
            Open::Array(n) => out.push_str(&format!("[{n}]")),
        }
    }
    (!out.is_empty()).then_some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        good: u64,
        bad: u64,
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Outer {
        name: String,
        items: Vec<Inner>,
    }

    fn err(text: &str) -> String {
        from_str::<Outer>(text, Path::new("dir/x.json"))
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn errors_name_the_file_and_the_field_path() {
        let e = err("{\"name\": \"a\", \"items\": [{\"good\": 1, \"bad\": 2},\n {\"good\": \"3\", \"bad\": 4}]}");
        assert!(e.starts_with("dir/x.json: field `items[1].good`:"), "{e}");
        assert!(e.contains("invalid type") && e.contains("line 2"), "{e}");
        let e = err("{\"name\": 7, \"items\": []}");
        assert!(e.contains("field `name`: invalid type"), "{e}");
        // An unknown key is named by the path that ends in it; a missing one by its object.
        let e = err("{\"name\": \"a\", \"items\": [{\"good\": 1, \"bda\": 2}]}");
        assert!(
            e.contains("field `items[0].bda`: unknown field `bda`"),
            "{e}"
        );
        let e = err("{\"name\": \"a\", \"items\": [{\"good\": 1}]}");
        assert!(e.contains("field `items[0]`: missing field `bad`"), "{e}");
        // Keys with escapes and brackets inside strings do not confuse the scan.
        let e = from_str::<std::collections::BTreeMap<String, Vec<u8>>>(
            r#"{"a\"[{": [1, 2], "b,c": [3, "x"]}"#,
            Path::new("m.json"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("field `b,c[1]`"), "{e}");
        // Syntax errors at the top level still name the file.
        let e = err("");
        assert!(e.starts_with("dir/x.json: ") && !e.contains("field"), "{e}");
        let e = from_slice::<Outer>(b"{\"name\": \"\xff\"", Path::new("b.json"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("b.json: "), "{e}");
    }
}
