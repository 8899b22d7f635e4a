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

/// The 1-based line of `text` where the TOML key `key` is assigned, if it is.
fn key_line(text: &str, key: &str) -> Option<usize> {
    text.lines()
        .position(|l| {
            let l = l.trim_start();
            let rest = l.strip_prefix(key).or_else(|| l.strip_prefix(&format!("\"{key}\"")));
            rest.is_some_and(|r| r.trim_start().starts_with('='))
        })
        .map(|i| i + 1)
}

/// `preset` with `over` written over it, read back as `T`. Errors name `source` and, when `text`
/// (the file `over` came from) assigns the offending key, its line.
pub fn apply<T: Serialize + DeserializeOwned>(
    preset: &T,
    over: &toml::Table,
    source: &str,
    text: Option<&str>,
) -> Result<T> {
    let mut base = toml::Table::try_from(preset).context("the preset as TOML")?;
    merge(&mut base, over);
    toml::Value::Table(base).try_into().map_err(|e: toml::de::Error| {
        let msg = e.message().trim().to_string();
        let key = msg.split('`').nth(1);
        match key.zip(text).and_then(|(k, t)| key_line(t, k)) {
            Some(line) => anyhow!("{source}:{line}: {msg}"),
            None => anyhow!("{source}: {msg}"),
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
        let o: Outer = apply(&PRESET, &over, "f.toml", Some(text)).unwrap();
        assert_eq!(
            o,
            Outer {
                n: 4,
                inner: Inner { a: 1.0, b: 5.0 }
            }
        );
        let empty: Outer = apply(&PRESET, &toml::Table::new(), "f.toml", None).unwrap();
        assert_eq!(empty, PRESET);
    }

    #[test]
    fn unknown_and_mistyped_keys_name_the_line() {
        let text = "n = 4\n[inner]\n  c = 1.0\n";
        let e = apply(&PRESET, &text.parse().unwrap(), "f.toml", Some(text))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("f.toml:3:") && e.contains("`c`"), "{e}");
        let text = "n = \"four\"\n";
        let e = apply(&PRESET, &text.parse().unwrap(), "f.toml", Some(text))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("f.toml"), "{e}");
        assert_eq!(key_line("x = 1\n \"y\" = 2\n", "y"), Some(2));
        assert_eq!(key_line("xy = 1\n", "x"), None);
    }
}
