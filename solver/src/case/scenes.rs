//! Parsing a case file, checking and merging its scenes, applying overrides.

use super::*;

/// Deep-merge `over` into `base` (tables merge, everything else replaces).
pub(super) fn merge(base: &mut toml::Table, over: &toml::Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

/// A diagnostic for a problem the TOML parser or serde found: `path` the field, `line` where the
/// base file has it (absent for merged text), `scene` the scene being merged.
pub(super) fn parse_diagnostic(
    file: &Path,
    scene: Option<&str>,
    path: String,
    msg: String,
    line: Option<usize>,
) -> Diagnostic {
    let hint = hint_for_serde_message(&msg);
    let mut loc = if path.is_empty() || path == "." { String::new() } else { path };
    if let Some(l) = line {
        loc = if loc.is_empty() { format!("line {l}") } else { format!("line {l}, field {loc}") };
    }
    if let Some(s) = scene {
        loc = format!("scene '{s}': {loc}");
    }
    let mut d = Diagnostic::new(msg).in_file(file);
    if !loc.is_empty() {
        d = d.at(loc);
    }
    if let Some(h) = hint {
        d = d.hint(h);
    }
    d
}

pub(super) fn first_line(m: &str) -> String {
    m.lines().find(|l| !l.trim().is_empty() && !l.starts_with("TOML parse error")).unwrap_or(m).trim().to_string()
}

/// Parse a case file, check every scene it defines (a typo in any scene is an error whichever
/// scene runs), then merge the chosen scene and apply the overrides.
pub(super) fn deserialize_case(
    text: &str,
    file: &Path,
    scene: Option<&str>,
    overrides: &[Override],
) -> Result<CaseFile> {
    let report =
        |path: String, msg: String, line: Option<usize>| Error::one(parse_diagnostic(file, None, path, msg, line));
    let de = toml::Deserializer::parse(text).map_err(|e| {
        let line = e.span().map(|s| line_of(text, s.start));
        report(String::new(), e.message().trim().to_string(), line)
    })?;
    let base: CaseFile = serde_path_to_error::deserialize(de).map_err(|e| {
        let line = e.inner().span().map(|s| line_of(text, s.start));
        report(e.path().to_string(), first_line(e.inner().message()), line)
    })?;
    let table: toml::Table = toml::from_str(text).map_err(|e| report(String::new(), e.message().to_string(), None))?;
    let mut c = Collector::default();
    for name in base.scenes.keys() {
        if let Err(e) = merged_spec(&table, file, Some(name), &[]) {
            c.diagnostics.extend(e.diagnostics);
        }
    }
    c.finish()?;
    if scene.is_none() && overrides.is_empty() {
        return Ok(base);
    }
    merged_spec(&table, file, scene, overrides)
}

/// The case with `scene` merged in and `overrides` applied, deserialized.
pub(super) fn merged_spec(
    table: &toml::Table,
    file: &Path,
    scene: Option<&str>,
    overrides: &[Override],
) -> Result<CaseFile> {
    let mut table = table.clone();
    if let Some(name) = scene {
        merge_scene(&mut table, file, name)?;
    }
    for o in overrides {
        o.apply(&mut table, file)?;
    }
    let report = |path: String, msg: String| Error::one(parse_diagnostic(file, scene, path, msg, None));
    let merged = toml::to_string(&table).map_err(|e| Error::msg(e.to_string()))?;
    let de = toml::Deserializer::parse(&merged).map_err(|e| report(String::new(), e.message().to_string()))?;
    serde_path_to_error::deserialize(de)
        .map_err(|e| annotate(report(e.path().to_string(), first_line(e.inner().message())), overrides))
}

/// Merge scene `name` of `table` into it.
pub(super) fn merge_scene(table: &mut toml::Table, file: &Path, name: &str) -> Result<()> {
    let scenes = table.get("scenes").and_then(|s| s.as_table()).cloned().unwrap_or_default();
    let Some(over) = scenes.get(name).and_then(|s| s.as_table()) else {
        let names: Vec<&str> = scenes.keys().map(|s| s.as_str()).collect();
        let mut d = Diagnostic::new(format!(
            "no scene named '{name}' (scenes: {})",
            if names.is_empty() { "none".into() } else { names.join(", ") }
        ))
        .in_file(file)
        .at("scenes");
        if let Some(h) = did_you_mean(name, names.iter().copied()) {
            d = d.hint(h);
        }
        return Err(d.into());
    };
    let mut over = over.clone();
    let scene_description = over.remove("description");
    // `replace = ["solver"]`: these top-level tables are replaced by the scene's, not
    // merged (e.g. a scene that switches the solver type drops the other solver's keys).
    if let Some(replace) = over.remove("replace") {
        let names: Vec<String> = match replace {
            toml::Value::Array(a) => a.iter().filter_map(|v| v.as_str().map(str::to_string)).collect(),
            other => {
                return Err(Diagnostic::new(format!("replace = {other} must be a list of table names"))
                    .in_file(file)
                    .at(format!("scenes.{name}.replace"))
                    .into())
            }
        };
        for n in names {
            table.remove(&n);
        }
    }
    merge(table, &over);
    if let Some(d) = scene_description {
        let base = table.get("description").and_then(|v| v.as_str()).unwrap_or("").to_string();
        let sd = d.as_str().unwrap_or("").to_string();
        table.insert(
            "description".into(),
            toml::Value::String(if base.is_empty() { sd } else { format!("{base} Scene: {sd}") }),
        );
    }
    Ok(())
}

/// Name the override in every diagnostic about a key it set.
pub(super) fn annotate(mut e: Error, overrides: &[Override]) -> Error {
    for d in &mut e.diagnostics {
        let Some(loc) = &d.location else { continue };
        if let Some(o) = overrides.iter().find(|o| o.concerns(loc)) {
            d.message = format!("{} (set by the override {})", d.message, o.display());
        }
    }
    e
}
