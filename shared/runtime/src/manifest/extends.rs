//! `extends`: a manifest built on others (their tables merged first), and TOML
//! errors that name the file, line and dotted key.
use super::*;

/// A manifest file as a TOML table, with everything it `extends` merged under it.
/// Each file is also parsed on its own first, so a mistake is reported against
/// the file and line where it is.
pub(super) fn load_value(
    path: &Path,
    stack: &mut Vec<PathBuf>,
) -> Result<toml::Table, ManifestError> {
    let file_err = |key: &str, message: String| ManifestError {
        file: path.display().to_string(),
        key: key.into(),
        message,
    };
    let text = std::fs::read_to_string(path)
        .map_err(|e| file_err("(file)", format!("cannot read: {e}")))?;
    let own = Manifest::parse(&text, path)?;
    let canon = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
    if stack.contains(&canon) {
        let chain: Vec<String> = stack.iter().map(|p| p.display().to_string()).collect();
        return Err(file_err(
            "extends",
            format!("cycle: {} -> {}", chain.join(" -> "), canon.display()),
        ));
    }
    stack.push(canon);
    let table: toml::Table = toml::from_str(&text).map_err(|e| syntax_error(&text, path, &e))?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut merged = toml::Table::new();
    for (i, base) in own.extends.iter().enumerate() {
        let base_path = dir.join(base);
        if !base_path.is_file() {
            return Err(file_err(
                &format!("extends[{i}]"),
                format!("no manifest at {}", base_path.display()),
            ));
        }
        merge_table(&mut merged, load_value(&base_path, stack)?);
    }
    stack.pop();
    merge_table(&mut merged, table);
    merged.remove("extends");
    Ok(merged)
}

/// `over`'s keys replace `base`'s; tables (not arrays) merge recursively.
fn merge_table(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_table(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// A TOML/serde error as a [`ManifestError`] naming the dotted key at the error's
/// position (e.g. `process.map-store.restart.policy`), the line and the problem.
pub(super) fn syntax_error(text: &str, path: &Path, e: &toml::de::Error) -> ManifestError {
    let at = e.span().map(|r| r.start).unwrap_or(0).min(text.len());
    let line_no = text[..at].matches('\n').count() + 1;
    ManifestError {
        file: path.display().to_string(),
        key: key_at(text, at).unwrap_or_else(|| "(syntax)".into()),
        message: format!("line {line_no}: {}", e.message()),
    }
}

/// The dotted key being defined at byte `at`: the last `[table]` header before it,
/// then the `key =` names of the line (outer to inner inline tables).
fn key_at(text: &str, at: usize) -> Option<String> {
    let line_start = text[..at].rfind('\n').map_or(0, |i| i + 1);
    let header = text[..line_start]
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('[') && !l.starts_with("[["))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim().to_string());
    let mut parts: Vec<String> = header.into_iter().collect();
    // Keys on this line before the error: `a = { b = { c = ` gives a.b.c; a key
    // whose inline table closed before the error position is dropped again.
    let mut depth_keys: Vec<String> = Vec::new();
    let mut word = String::new();
    let mut last_key: Option<String> = None;
    let mut in_str = false;
    for ch in text[line_start..at].chars() {
        match ch {
            '"' => in_str = !in_str,
            _ if in_str => {}
            '=' => {
                let k = word.trim().trim_matches('"').to_string();
                if !k.is_empty() {
                    last_key = Some(k);
                }
                word.clear();
            }
            '{' => {
                if let Some(k) = last_key.take() {
                    depth_keys.push(k);
                }
                word.clear();
            }
            '}' => {
                depth_keys.pop();
                last_key = None;
                word.clear();
            }
            ',' => {
                last_key = None;
                word.clear();
            }
            c => word.push(c),
        }
    }
    parts.extend(depth_keys);
    parts.extend(last_key);
    (!parts.is_empty()).then(|| parts.join("."))
}
