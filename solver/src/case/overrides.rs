//! Structured overrides: `--set key.path=value` on the command line, `set={...}` in the Python
//! bindings. Each replaces one value of the case after the scene merge; the result is validated
//! like the file itself, and a problem found at an overridden key names the override.

use std::path::Path;

use crate::error::{Diagnostic, Error, Result};

/// The value type of an override (for callers that build [`Override`]s themselves).
pub use toml;

/// One override: a dotted key path into the case (`materials.hard.youngs_modulus`; a number
/// indexes an array, `element_sets.0.formulation`) and the value to put there.
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    pub key: String,
    pub value: toml::Value,
}

impl Override {
    pub fn new(key: impl Into<String>, value: toml::Value) -> Self {
        Override { key: key.into(), value }
    }

    /// Parse `key.path=value`. The value is read as a TOML value (`3e5`, `true`, `[2, 2, 20]`,
    /// `"dr"`); text that is not one is taken as a string (`solver.type=dr`).
    pub fn parse(s: &str) -> Result<Self> {
        let Some((key, value)) = s.split_once('=') else {
            return Err(Diagnostic::new(format!("--set '{s}': expected KEY.PATH=VALUE")).at("--set").into());
        };
        let key = key.trim();
        if key.is_empty() || key.split('.').any(|p| p.trim().is_empty()) {
            return Err(Diagnostic::new(format!("--set '{s}': the key '{key}' is not a dotted path (a.b.c)"))
                .at("--set")
                .into());
        }
        let text = value.trim();
        let value = match format!("v = {text}").parse::<toml::Table>() {
            Ok(mut t) if t.len() == 1 => t.remove("v").expect("one key"),
            _ => toml::Value::String(text.to_string()),
        };
        Ok(Override::new(key, value))
    }

    /// `key=value`, as the user would write it.
    pub fn display(&self) -> String {
        format!("{}={}", self.key, self.value)
    }

    /// Put the value at the key path in `table` (missing tables are created; an array element
    /// must exist). A path through something that is not a table or array is an error.
    pub fn apply(&self, table: &mut toml::Table, file: &Path) -> Result<()> {
        let mut root = toml::Value::Table(std::mem::take(table));
        let result = self.apply_value(&mut root, file);
        if let toml::Value::Table(t) = root {
            *table = t;
        }
        result
    }

    fn apply_value(&self, root: &mut toml::Value, file: &Path) -> Result<()> {
        let parts: Vec<&str> = self.key.split('.').map(str::trim).collect();
        let err = |msg: String| -> Error {
            Diagnostic::new(format!("--set {}: {msg}", self.display())).in_file(file).at(self.key.clone()).into()
        };
        let (last, head) = parts.split_last().expect("a non-empty key");
        let mut cur: &mut toml::Value = root;
        let mut walked = String::new();
        for p in head {
            let next = match cur {
                toml::Value::Table(t) => {
                    t.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()))
                }
                toml::Value::Array(a) => {
                    let n = a.len();
                    match p.parse::<usize>().ok().and_then(|i| a.get_mut(i)) {
                        Some(v) => v,
                        None => return Err(err(format!("'{walked}' is a list of {n}; '{p}' is not an index in it"))),
                    }
                }
                other => {
                    return Err(err(format!("'{walked}' is the value {other}, not a table: '{p}' cannot be set in it")))
                }
            };
            walked = if walked.is_empty() { p.to_string() } else { format!("{walked}.{p}") };
            cur = next;
        }
        match cur {
            toml::Value::Table(t) => {
                t.insert(last.to_string(), self.value.clone());
            }
            toml::Value::Array(a) => {
                let n = a.len();
                match last.parse::<usize>().ok().and_then(|i| a.get_mut(i)) {
                    Some(v) => *v = self.value.clone(),
                    None => return Err(err(format!("'{walked}' is a list of {n}; '{last}' is not an index in it"))),
                }
            }
            other => return Err(err(format!("'{walked}' is the value {other}, not a table"))),
        }
        Ok(())
    }

    /// Whether a diagnostic at `location` (a dotted field path, maybe behind "line N, field " or
    /// "scene 's': ") concerns this override: the location is the key, inside it, or the table
    /// that holds it (an unknown key is reported at its table).
    pub fn concerns(&self, location: &str) -> bool {
        let loc = location.rsplit(": ").next().unwrap_or(location);
        let loc = loc.rsplit("field ").next().unwrap_or(loc);
        let norm = |s: &str| s.replace('[', ".").replace(']', "");
        let (loc, key) = (norm(loc), norm(&self.key));
        let inside = |a: &str, b: &str| a == b || a.starts_with(&format!("{b}."));
        !loc.is_empty() && (inside(&loc, &key) || inside(&key, &loc))
    }
}
