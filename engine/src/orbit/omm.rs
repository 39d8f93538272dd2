//! CelesTrak OMM (GP) element sets in JSON: an array of flat objects
//! (`OBJECT_NAME`, `EPOCH`, `MEAN_MOTION`, …), as served by
//! `gp.php?FORMAT=json`. Numbers may also be given as strings; unknown keys
//! (such as a collector's `date_fetched`) are ignored.
//!
//! Each object is deserialised by the `sgp4` crate (`sgp4::Elements`
//! implements serde), after this module has checked that every field SGP4
//! needs is present, so that a missing field is reported by name with the
//! object's index and line rather than as a bare serde message.

use std::path::Path;

use serde_json::Value;

use super::propagate::ElementSet;
use crate::error::{Error, Result};

/// The keys every OMM object must carry.
pub const REQUIRED_FIELDS: [&str; 17] = [
    "OBJECT_NAME",
    "OBJECT_ID",
    "EPOCH",
    "MEAN_MOTION",
    "ECCENTRICITY",
    "INCLINATION",
    "RA_OF_ASC_NODE",
    "ARG_OF_PERICENTER",
    "MEAN_ANOMALY",
    "EPHEMERIS_TYPE",
    "CLASSIFICATION_TYPE",
    "NORAD_CAT_ID",
    "ELEMENT_SET_NO",
    "REV_AT_EPOCH",
    "BSTAR",
    "MEAN_MOTION_DOT",
    "MEAN_MOTION_DDOT",
];

/// Parse an OMM JSON text (an array of objects, or one object) into element
/// sets. `source` names the text in errors and in [`ElementSet::source`];
/// [`ElementSet::line`] is the line of each object's opening brace.
pub fn parse_omm_json(text: &str, source: &Path) -> Result<Vec<ElementSet>> {
    let value: Value = serde_json::from_str(text).map_err(|e| {
        Error::decode_at(
            source,
            format!("line {} column {}", e.line(), e.column()),
            format!("not valid OMM JSON: {e}"),
        )
    })?;
    let starts = object_start_lines(text);
    let objects = match value {
        Value::Array(items) => items,
        obj @ Value::Object(_) => vec![obj],
        _ => {
            return Err(Error::decode(
                source,
                "OMM JSON must be an array of objects (or one object)",
            ));
        }
    };
    let mut out = Vec::with_capacity(objects.len());
    for (index, obj) in objects.into_iter().enumerate() {
        let line = starts.get(index).copied().unwrap_or(0);
        let loc = format!("line {line}, object {index}");
        let map = obj
            .as_object()
            .ok_or_else(|| Error::decode_at(source, &loc, "expected a JSON object"))?;
        for key in REQUIRED_FIELDS {
            match map.get(key) {
                None => {
                    return Err(Error::decode_at(
                        source,
                        &loc,
                        format!("missing field {key}"),
                    ));
                }
                Some(Value::Null) => {
                    return Err(Error::decode_at(
                        source,
                        &loc,
                        format!("field {key} is null"),
                    ));
                }
                Some(_) => {}
            }
        }
        let elements: sgp4::Elements = serde_json::from_value(obj)
            .map_err(|e| Error::decode_at(source, &loc, format!("bad OMM field: {e}")))?;
        out.push(ElementSet::from_elements(elements, source, line)?);
    }
    Ok(out)
}

/// 1-based line numbers of the `{` that open the top-level array's objects
/// (or of a lone top-level object), found by a small scan that skips strings.
fn object_start_lines(text: &str) -> Vec<usize> {
    let mut lines = Vec::new();
    let mut line = 1usize;
    let mut depth = 0usize;
    let mut in_string = false;
    let mut escaped = false;
    let mut top_is_object = false;
    for c in text.chars() {
        if c == '\n' {
            line += 1;
        }
        if in_string {
            if escaped {
                escaped = false;
            } else if c == '\\' {
                escaped = true;
            } else if c == '"' {
                in_string = false;
            }
            continue;
        }
        match c {
            '"' => in_string = true,
            '[' | '{' => {
                if depth == 0 && c == '{' {
                    top_is_object = true;
                    lines.push(line);
                } else if depth == 1 && c == '{' && !top_is_object {
                    lines.push(line);
                }
                depth += 1;
            }
            ']' | '}' => depth = depth.saturating_sub(1),
            _ => {}
        }
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    const ONE: &str = r#"{
        "OBJECT_NAME": "ISS (ZARYA)",
        "OBJECT_ID": "1998-067A",
        "EPOCH": "2024-10-20T02:29:53.999808",
        "MEAN_MOTION": 15.50099278,
        "ECCENTRICITY": 0.0009426,
        "INCLINATION": 51.6402,
        "RA_OF_ASC_NODE": 56.6583,
        "ARG_OF_PERICENTER": 87.2456,
        "MEAN_ANOMALY": 253.3897,
        "EPHEMERIS_TYPE": 0,
        "CLASSIFICATION_TYPE": "U",
        "NORAD_CAT_ID": 25544,
        "ELEMENT_SET_NO": 999,
        "REV_AT_EPOCH": 47791,
        "BSTAR": 0.00040362,
        "MEAN_MOTION_DOT": 0.00022758,
        "MEAN_MOTION_DDOT": 0,
        "date_fetched": "2024-10-20T07:13:33.031845Z"
    }"#;

    fn p() -> &'static Path {
        Path::new("gp.json")
    }

    #[test]
    fn array_of_objects_with_lines() {
        let text = format!("[\n{ONE},\n{ONE}\n]\n");
        let sets = parse_omm_json(&text, p()).unwrap();
        assert_eq!(sets.len(), 2);
        assert_eq!(sets[0].line, 2);
        assert_eq!(sets[1].line, 2 + ONE.lines().count());
        assert_eq!(sets[0].norad_id, 25544);
        assert_eq!(sets[0].name.as_deref(), Some("ISS (ZARYA)"));
        assert_eq!(
            sets[0].epoch.to_rfc3339(),
            "2024-10-20T02:29:53.999808+00:00"
        );
        // A single object is accepted too.
        assert_eq!(parse_omm_json(ONE, p()).unwrap()[0].line, 1);
    }

    #[test]
    fn missing_field_names_file_index_and_field() {
        let broken = ONE.replace("\"MEAN_MOTION\": 15.50099278,", "");
        let text = format!("[\n{ONE},\n{broken}\n]");
        let e = parse_omm_json(&text, p()).unwrap_err().to_string();
        assert!(
            e.contains("gp.json")
                && e.contains("object 1")
                && e.contains("missing field MEAN_MOTION"),
            "{e}"
        );
    }

    #[test]
    fn bad_values_are_errors() {
        let bad = ONE.replace("\"ECCENTRICITY\": 0.0009426", "\"ECCENTRICITY\": \"abc\"");
        let e = parse_omm_json(&bad, p()).unwrap_err().to_string();
        assert!(e.contains("object 0") && e.contains("bad OMM field"), "{e}");
        let bad = ONE.replace("\"INCLINATION\": 51.6402", "\"INCLINATION\": 251.6402");
        let e = parse_omm_json(&bad, p()).unwrap_err().to_string();
        assert!(e.contains("inclination"), "{e}");
        let e = parse_omm_json("[1, 2]", p()).unwrap_err().to_string();
        assert!(e.contains("expected a JSON object"), "{e}");
        let e = parse_omm_json("[{", p()).unwrap_err().to_string();
        assert!(e.contains("not valid OMM JSON"), "{e}");
    }

    #[test]
    fn braces_inside_strings_do_not_confuse_line_numbers() {
        let named = ONE.replace("ISS (ZARYA)", "ISS {\\\"odd\\\" [name]}");
        let text = format!("[\n{named},\n{ONE}]");
        let sets = parse_omm_json(&text, p()).unwrap();
        assert_eq!(sets[1].line, 2 + ONE.lines().count());
    }
}
