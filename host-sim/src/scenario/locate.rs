//! Where a key of a TOML document is: the line of a dotted path such as
//! `obstacles[2].radius_m`, and the path of the value at a byte offset. Scenario errors use it
//! to name the field and its line, whether the error came from the TOML parser, from serde or
//! from validation after parsing.

use toml::de::{DeTable, DeValue};
use toml::Spanned;

/// One step of a key path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PathStep {
    /// A table key.
    Key(String),
    /// An array index.
    Index(usize),
}

/// Splits `a.b[2].c` into steps.
pub fn parse_path(path: &str) -> Vec<PathStep> {
    let mut steps = Vec::new();
    for part in path.split('.') {
        let (name, rest) = part.split_once('[').map_or((part, ""), |(n, r)| (n, r));
        if !name.is_empty() {
            steps.push(PathStep::Key(name.to_string()));
        }
        for index in rest.split('[') {
            if let Ok(i) = index.trim_end_matches(']').parse() {
                steps.push(PathStep::Index(i));
            }
        }
    }
    steps
}

/// 1-based line of byte `offset` in `source`.
pub fn line_of_offset(source: &str, offset: usize) -> usize {
    let end = offset.min(source.len());
    source.as_bytes()[..end]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// The line of the deepest existing prefix of `path` (the key itself if present, else the
/// table that should hold it), or `None` when the source does not parse.
pub fn line_of_path(source: &str, path: &str) -> Option<usize> {
    let root = DeTable::parse(source).ok()?;
    let mut span = None;
    let mut table: Option<&DeTable<'_>> = Some(root.get_ref());
    let mut value: Option<&Spanned<DeValue<'_>>> = None;
    for step in parse_path(path) {
        let next = match (&step, table, value) {
            (PathStep::Key(k), Some(t), _) => {
                t.get_key_value(k.as_str()).map(|(key, v)| (key.span(), v))
            }
            (PathStep::Index(i), _, Some(v)) => match v.get_ref() {
                DeValue::Array(a) => a.get(*i).map(|x| (x.span(), x)),
                _ => None,
            },
            _ => None,
        };
        let Some((key_span, v)) = next else { break };
        span = Some(key_span.start);
        value = Some(v);
        table = match v.get_ref() {
            DeValue::Table(t) => Some(t),
            _ => None,
        };
    }
    span.map(|s| line_of_offset(source, s))
}

/// For text that does not parse: the dotted path of the `key = …` written on `line` (1-based),
/// read from the line itself and the nearest table header above it.
pub fn key_on_line(source: &str, line: usize) -> Option<String> {
    let lines: Vec<&str> = source.lines().collect();
    let text = lines.get(line.checked_sub(1)?)?;
    let key = text.split_once('=')?.0.trim();
    let is_key = |k: &str| {
        !k.is_empty()
            && k.chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    };
    if !is_key(key) {
        return None;
    }
    let header = lines[..line - 1]
        .iter()
        .rposition(|l| l.trim_start().starts_with('['));
    let Some(h) = header else {
        return Some(key.to_string());
    };
    let head = lines[h].trim();
    if let Some(name) = head
        .strip_prefix("[[")
        .and_then(|x| x.split_once("]]"))
        .map(|x| x.0.trim())
    {
        let index = lines[..h]
            .iter()
            .filter(|l| {
                l.trim()
                    .strip_prefix("[[")
                    .is_some_and(|x| x.starts_with(name))
            })
            .count();
        Some(format!("{name}[{index}].{key}"))
    } else {
        let name = head.trim_start_matches('[').split(']').next()?.trim();
        Some(format!("{name}.{key}"))
    }
}

/// The dotted path of the innermost key whose key or value contains byte `offset`.
pub fn path_at_offset(source: &str, offset: usize) -> Option<String> {
    let root = DeTable::parse(source).ok()?;
    find_in_table(root.get_ref(), offset)
}

// A `[table]`'s own span covers only its header, so a table is searched by its entries.
fn find_in_table(table: &DeTable<'_>, offset: usize) -> Option<String> {
    table.iter().find_map(|(key, value)| {
        let name = key.get_ref();
        if let Some(inner) = find_in_value(value, offset) {
            return Some(join(name, &inner));
        }
        (key.span().contains(&offset) || value.span().contains(&offset)).then(|| name.to_string())
    })
}

fn find_in_value(value: &Spanned<DeValue<'_>>, offset: usize) -> Option<String> {
    match value.get_ref() {
        DeValue::Table(t) => find_in_table(t, offset),
        DeValue::Array(a) => a.iter().enumerate().find_map(|(i, item)| {
            let inner = find_in_value(item, offset);
            match inner {
                Some(p) => Some(format!("[{i}]{}", dotted(&p))),
                None => item.span().contains(&offset).then(|| format!("[{i}]")),
            }
        }),
        _ => None,
    }
}

fn join(name: &str, inner: &str) -> String {
    if inner.starts_with('[') {
        format!("{name}{inner}")
    } else {
        format!("{name}.{inner}")
    }
}

fn dotted(p: &str) -> String {
    if p.starts_with('[') {
        p.to_string()
    } else {
        format!(".{p}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOC: &str = "name = \"x\"\n\n[barrier]\nmu = 0.05\ndelta_m2 = 0.9\n\n[[obstacles]]\ncenter_ned_m = [1.0, 2.0, 0.0]\n\n[[obstacles]]\nradius_m = 0.5\ncenter_ned_m = [3.0, 2.0, 0.0]\n";

    #[test]
    fn paths_split_into_keys_and_indices() {
        assert_eq!(
            parse_path("obstacles[1].radius_m"),
            vec![
                PathStep::Key("obstacles".into()),
                PathStep::Index(1),
                PathStep::Key("radius_m".into())
            ]
        );
    }

    #[test]
    fn line_of_a_key_in_a_table_and_in_an_array_of_tables() {
        assert_eq!(line_of_path(DOC, "barrier.delta_m2"), Some(5));
        assert_eq!(line_of_path(DOC, "obstacles[1].radius_m"), Some(11));
        assert_eq!(line_of_path(DOC, "obstacles[0].center_ned_m"), Some(8));
        // A missing key points at the deepest prefix that exists.
        assert_eq!(line_of_path(DOC, "barrier.delta1_m2"), Some(3));
        assert_eq!(line_of_path(DOC, "name"), Some(1));
    }

    #[test]
    fn path_of_an_offset() {
        let at = DOC.find("0.9").unwrap();
        assert_eq!(path_at_offset(DOC, at).as_deref(), Some("barrier.delta_m2"));
        let at = DOC.find("3.0").unwrap();
        assert_eq!(
            path_at_offset(DOC, at).as_deref(),
            Some("obstacles[1].center_ned_m[0]")
        );
    }
}
