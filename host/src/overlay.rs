//! A preset with the fields of a TOML table written over it: how soil-bin files, virtual-test
//! files and calibration plans change a preset without restating it. Nested tables merge key by
//! key, so `[soil_soil] surface_energy = 0.0` keeps the preset's other contact parameters.

use std::path::Path;

use anyhow::{anyhow, Context, Result};
use serde::de::DeserializeOwned;
use serde::Serialize;

/// Overwrites `base`'s keys with `over`'s, recursing into tables.
pub fn merge(base: &mut toml::Table, over: &toml::Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

/// One step of a path into a TOML document: a key or an array index.
#[derive(Debug, Clone, PartialEq)]
enum Step {
    Key(String),
    Index(usize),
}

/// The path serde reported, as steps and as text (`soil_soil.static_friction`, `factor[2].low`).
fn steps(path: &serde_path_to_error::Path) -> (Vec<Step>, String) {
    use serde_path_to_error::Segment;
    let mut out = Vec::new();
    for seg in path.iter() {
        match seg {
            Segment::Map { key } | Segment::Enum { variant: key } => out.push(Step::Key(key.clone())),
            Segment::Seq { index } => out.push(Step::Index(*index)),
            Segment::Unknown => {}
        }
    }
    (out, path.to_string())
}

/// The 1-based line of `text` where the value at `path` is written: the deepest step of the
/// path that the text itself assigns (a key coming from the preset has no line of its own).
fn path_line(text: &str, path: &[Step]) -> Option<usize> {
    let doc = toml_edit::ImDocument::parse(text).ok()?;
    let mut item: &toml_edit::Item = doc.as_item();
    let mut span = None;
    for step in path {
        let (next, here) = match step {
            Step::Key(k) => {
                let (key, next) = item.as_table_like()?.get_key_value(k)?;
                (next, key.span().or_else(|| next.span()))
            }
            Step::Index(i) => {
                // Array entries are not items: the walk ends at the entry (or its table's header).
                let entry = match item {
                    toml_edit::Item::ArrayOfTables(a) => a.get(*i)?.span(),
                    _ => item.as_array()?.get(*i)?.span(),
                };
                return entry.or(span).map(|r| line_of(text, r.start));
            }
        };
        span = here.or(span);
        item = next;
    }
    span.map(|r| line_of(text, r.start))
}

/// The 1-based line of byte offset `at`.
fn line_of(text: &str, at: usize) -> usize {
    text[..at.min(text.len())].matches('\n').count() + 1
}

/// `preset` with `over` written over it, read back as `T`. `over` is the table at dotted path
/// `table` ("" for the root) of the file `source`. Errors name `source`, the path of the
/// offending field and, when `text` (the file's text) writes it, its line.
pub fn apply<T: Serialize + DeserializeOwned>(
    preset: &T,
    over: &toml::Table,
    source: &str,
    table: &str,
    text: Option<&str>,
) -> Result<T> {
    let mut base = toml::Table::try_from(preset).context("the preset as TOML")?;
    merge(&mut base, over);
    serde_path_to_error::deserialize(toml::Value::Table(base)).map_err(|e| {
        let (inner, shown) = steps(e.path());
        let mut path: Vec<Step> = table
            .split('.')
            .filter(|k| !k.is_empty())
            .map(|k| Step::Key(k.to_string()))
            .collect();
        path.extend(inner);
        let shown = match (table.is_empty(), shown.as_str()) {
            (true, _) => shown,
            (false, ".") => table.to_string(),
            (false, _) => format!("{table}.{shown}"),
        };
        let msg = e.inner().message().trim().to_string();
        let at = if path.is_empty() {
            String::new()
        } else {
            format!(" {shown}:")
        };
        match text.and_then(|t| path_line(t, &path)) {
            Some(line) => anyhow!("{source}:{line}:{at} {msg}"),
            None => anyhow!("{source}:{at} {msg}"),
        }
    })
}

/// Reads `path` as TOML into `T`; an error names the file and line. Returns the value and the text.
pub fn read_toml<T: DeserializeOwned>(path: &Path) -> Result<(T, String)> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let value = toml::from_str(&text).map_err(|e| {
        let line = e
            .span()
            .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1)
            .unwrap_or(0);
        anyhow!("{}:{line}: {}", path.display(), e.message().trim())
    })?;
    Ok((value, text))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Serialize, serde::Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Inner {
        a: f64,
        b: f64,
    }

    #[derive(Debug, Serialize, serde::Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Outer {
        n: u32,
        inner: Inner,
    }

    const PRESET: Outer = Outer {
        n: 3,
        inner: Inner { a: 1.0, b: 2.0 },
    };

    #[test]
    fn a_nested_field_keeps_its_siblings() {
        let text = "n = 4\n[inner]\nb = 5.0\n";
        let over: toml::Table = text.parse().unwrap();
        let o: Outer = apply(&PRESET, &over, "f.toml", "", Some(text)).unwrap();
        assert_eq!(
            o,
            Outer {
                n: 4,
                inner: Inner { a: 1.0, b: 5.0 }
            }
        );
        let empty: Outer = apply(&PRESET, &toml::Table::new(), "f.toml", "", None).unwrap();
        assert_eq!(empty, PRESET);
    }

    /// The error of overlaying the whole of `text` on the preset.
    fn error_of(text: &str) -> String {
        apply(&PRESET, &text.parse().unwrap(), "f.toml", "", Some(text))
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn unknown_and_mistyped_keys_name_the_line() {
        let text = "n = 4\n[inner]\n  c = 1.0\n";
        let e = error_of(text);
        assert!(e.starts_with("f.toml:3:") && e.contains("`c`"), "{e}");
        let text = "n = \"four\"\n";
        let e = error_of(text);
        assert!(e.starts_with("f.toml:1: n:"), "{e}");
        // A key name that also exists in another table: the line of the one at fault.
        let text = "n = 4\n\n[inner]\na = 2.0\nn = 5\n";
        let e = error_of(text);
        assert!(e.starts_with("f.toml:5: inner.n:"), "{e}");
        let text = "n = 4\n\n[inner]\na = 2.0\nb = \"five\"\n";
        let e = error_of(text);
        assert!(e.starts_with("f.toml:5: inner.b:"), "{e}");
        // Inline tables and quoted keys.
        let text = "\"inner\" = { a = 1.0, zz = 3 }\n";
        let e = error_of(text);
        assert!(e.starts_with("f.toml:1: inner.zz:") && e.contains("`zz`"), "{e}");
        // The overlay is a table inside the file: its path leads the way to the line.
        let text = "preset = \"x\"\n[bin]\nn = 4\n[bin.inner]\nzz = 1\n";
        let file: toml::Table = text.parse().unwrap();
        let over = file["bin"].as_table().unwrap();
        let e = apply(&PRESET, over, "f.toml", "bin", Some(text))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("f.toml:5: bin.inner.zz:"), "{e}");
    }

    proptest::proptest! {
        /// Any text that parses as TOML gets a result or an error naming the file, never a panic.
        #[test]
        fn any_overlay_text_is_answered_without_panic(
            lines in proptest::collection::vec(
                proptest::sample::select(vec![
                    "n = 4", "n = \"x\"", "[inner]", "[bin]", "[bin.inner]", "a = 1.5", "b = [1, 2]",
                    "zz = {a = 1}", "\"inner\" = { a = 1.0 }", "[[inner]]", "c = 1", "# é ✓", "",
                ]),
                0..8,
            )
        ) {
            let text = lines.join("\n");
            if let Ok(over) = text.parse::<toml::Table>() {
                for table in ["", "bin"] {
                    let sub = if table.is_empty() { Some(&over) } else { over.get(table).and_then(|v| v.as_table()) };
                    if let Some(sub) = sub {
                        if let Err(e) = apply(&PRESET, sub, "f.toml", table, Some(&text)) {
                            proptest::prop_assert!(e.to_string().starts_with("f.toml"));
                        }
                    }
                }
            }
        }
    }
}
