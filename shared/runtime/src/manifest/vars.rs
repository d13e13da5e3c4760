//! Manifest variables: `{name}` substitution and the resolution of `[vars]`
//! that refer to each other.
use super::*;

impl Manifest {
    pub(super) fn var_value(
        &self,
        k: &str,
        builtins: &BTreeMap<String, String>,
        stack: &mut Vec<String>,
    ) -> Result<String, ManifestError> {
        if let Some(v) = builtins.get(k) {
            return Ok(v.clone());
        }
        if stack.iter().any(|s| s == k) {
            stack.push(k.to_string());
            return Err(self.err(
                format!("vars.{}", stack[0]),
                format!(
                    "variables refer to each other in a cycle: {}",
                    stack.join(" -> ")
                ),
            ));
        }
        let Some(raw) = self.vars.get(k) else {
            return Err(self.err(format!("vars.{k}"), "not declared"));
        };
        stack.push(k.to_string());
        // Resolve every referenced name first, then substitute.
        let mut env = builtins.clone();
        for name in referenced(raw) {
            if builtins.contains_key(&name) {
                continue;
            }
            if self.vars.contains_key(&name) {
                let v = self.var_value(&name, builtins, stack)?;
                env.insert(name, v);
            }
        }
        stack.pop();
        substitute(raw, &env).map_err(|m| self.err(format!("vars.{k}"), m))
    }
}

/// Names referenced as `{name}` in `s`.
pub(super) fn referenced(s: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = s;
    while let Some(i) = rest.find('{') {
        if rest[i..].starts_with("{{") {
            rest = &rest[i + 2..];
            continue;
        }
        match rest[i + 1..].find('}') {
            Some(j) => {
                out.push(rest[i + 1..i + 1 + j].to_string());
                rest = &rest[i + 2 + j..];
            }
            None => break,
        }
    }
    out
}

/// Replace `{name}` by its value; `{{` and `}}` are literal braces.
pub fn substitute(s: &str, vars: &BTreeMap<String, String>) -> Result<String, String> {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.char_indices().peekable();
    while let Some((i, c)) = chars.next() {
        match c {
            '{' if chars.peek().map(|p| p.1) == Some('{') => {
                chars.next();
                out.push('{');
            }
            '}' if chars.peek().map(|p| p.1) == Some('}') => {
                chars.next();
                out.push('}');
            }
            '{' => {
                let Some(j) = s[i + 1..].find('}') else {
                    return Err(format!(
                        "unclosed '{{' in {s:?} (write {{{{ for a literal brace)"
                    ));
                };
                let name = &s[i + 1..i + 1 + j];
                match vars.get(name) {
                    Some(v) => out.push_str(v),
                    None => {
                        return Err(format!(
                            "unknown variable {{{name}}} in {s:?} (known: {})",
                            vars.keys().cloned().collect::<Vec<_>>().join(", ")
                        ))
                    }
                }
                while let Some((k, _)) = chars.peek() {
                    if *k <= i + 1 + j {
                        chars.next();
                    } else {
                        break;
                    }
                }
            }
            '}' => {
                return Err(format!(
                    "stray '}}' in {s:?} (write }}}} for a literal brace)"
                ))
            }
            c => out.push(c),
        }
    }
    Ok(out)
}
