//! Two-line element sets: the text format, validated field by field.
//!
//! Accepted input (any mix, one file or buffer):
//! - 2-line sets (`1 …` then `2 …`), as Space-Track histories are written;
//! - 3-line sets: a name line before line 1 (`ISS (ZARYA)`, or Space-Track's
//!   `0 ISS (ZARYA)`);
//! - blank lines anywhere, trailing spaces, `\r\n` line ends;
//! - explicit `+` signs in the three signed fields of line 1
//!   (`+.00004251 +00000-0 +71414-4`), as the 2017 Space-Track history writes
//!   them. They are replaced by spaces before the `sgp4` crate sees the line;
//!   a `+` counts 0 in the checksum either way.
//!
//! Every line is checked here before [`sgp4::Elements::from_tle`] is called,
//! because that function reads bytes without UTF-8 checks and underflows when
//! the checksum column holds a non-digit. Errors name the file, the line and
//! (for a bad field) the field and its 1-based columns, as TLE documentation
//! counts them.

use std::path::Path;

use crate::error::{Error, Result};

/// Width of a TLE data line, characters.
pub const TLE_LINE_LEN: usize = 69;

/// One set as it appeared in the text: the optional name and the two data
/// lines (already `+`-normalised), with the 1-based line number of line 1.
#[derive(Clone, Debug, PartialEq)]
pub struct RawTle {
    pub name: Option<String>,
    pub line1: String,
    pub line2: String,
    /// 1-based line number of data line 1 in the source.
    pub line: usize,
}

/// The mod-10 TLE checksum of the first 68 characters: digits count their
/// value, `-` counts 1, everything else 0.
pub fn checksum(line: &[u8]) -> u32 {
    line.iter()
        .take(TLE_LINE_LEN - 1)
        .map(|&c| match c {
            b'0'..=b'9' => u32::from(c - b'0'),
            b'-' => 1,
            _ => 0,
        })
        .sum::<u32>()
        % 10
}

/// Split a TLE text into raw sets, validating each data line completely
/// (layout, checksum, every numeric field, catalogue numbers that match).
///
/// `source` only names the text in error messages.
pub fn parse_tle_text(text: &str, source: &Path) -> Result<Vec<RawTle>> {
    let mut out = Vec::new();
    // (line number, text) of a name line waiting for its line 1.
    let mut pending_name: Option<(usize, String)> = None;
    // (line number, normalised text) of a line 1 waiting for its line 2.
    let mut pending_l1: Option<(usize, String)> = None;

    for (idx, raw_line) in text.lines().enumerate() {
        let n = idx + 1;
        let line = raw_line.trim_end();
        if line.trim_start().is_empty() {
            continue;
        }
        let kind = classify(line);
        match (kind, pending_l1.take()) {
            (LineKind::Data1, None) => {
                let l1 = validate_data_line(line, 1, source, n)?;
                pending_l1 = Some((n, l1));
            }
            (LineKind::Data2, Some((n1, l1))) => {
                let l2 = validate_data_line(line, 2, source, n)?;
                check_same_catalog(&l1, &l2, source, n)?;
                out.push(RawTle {
                    name: pending_name.take().map(|(_, s)| s),
                    line1: l1,
                    line2: l2,
                    line: n1,
                });
            }
            (LineKind::Data2, None) => {
                return Err(at(
                    source,
                    n,
                    "found TLE line 2 without a line 1 before it (wrong line number?)",
                ));
            }
            (LineKind::Data1, Some((n1, _))) => {
                return Err(at(
                    source,
                    n,
                    format!(
                        "expected TLE line 2 (starting with '2 ') after line 1 at line {n1}, found another line 1"
                    ),
                ));
            }
            (LineKind::Name, Some((n1, _))) => {
                return Err(at(
                    source,
                    n,
                    format!(
                        "expected TLE line 2 (starting with '2 ') after line 1 at line {n1}, found {:?}",
                        excerpt(line)
                    ),
                ));
            }
            (LineKind::Name, None) => {
                if let Some((nn, _)) = &pending_name {
                    return Err(at(
                        source,
                        n,
                        format!(
                            "expected TLE line 1 (starting with '1 ') after the name line {nn}, found {:?}",
                            excerpt(line)
                        ),
                    ));
                }
                pending_name = Some((n, name_of(line)));
            }
        }
    }
    if let Some((n1, _)) = pending_l1 {
        return Err(at(
            source,
            n1,
            "TLE line 1 is not followed by a line 2 (file truncated?)",
        ));
    }
    if let Some((nn, name)) = pending_name {
        return Err(at(
            source,
            nn,
            format!("name line {name:?} is not followed by a TLE (file truncated?)"),
        ));
    }
    Ok(out)
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum LineKind {
    Data1,
    Data2,
    Name,
}

/// A line starting with `1 ` or `2 ` is a data line (of whatever length, so
/// that a truncated line is reported as such); anything else names a set.
fn classify(line: &str) -> LineKind {
    let b = line.as_bytes();
    match (b.first(), b.get(1)) {
        (Some(b'1'), Some(b' ')) => LineKind::Data1,
        (Some(b'2'), Some(b' ')) => LineKind::Data2,
        _ => LineKind::Name,
    }
}

/// The name of a set from its name line: trimmed, without Space-Track's
/// `0 ` prefix.
fn name_of(line: &str) -> String {
    let t = line.trim();
    t.strip_prefix("0 ").map(str::trim).unwrap_or(t).to_string()
}

fn excerpt(line: &str) -> String {
    line.chars().take(40).collect()
}

fn at(source: &Path, line: usize, msg: impl Into<String>) -> Error {
    Error::decode_at(source, format!("line {line}"), msg)
}

/// A fixed-width field: name and 0-based half-open column range.
struct Field {
    name: &'static str,
    start: usize,
    end: usize,
    kind: FieldKind,
}

#[derive(Clone, Copy)]
enum FieldKind {
    /// Catalogue number: 5 digits, or Alpha-5 (letter A–Z without I and O, then 4 digits).
    Catalog,
    /// One of `U`, `C`, `S`.
    Classification,
    /// Blank, or 2-digit launch year then launch number and piece.
    Designator,
    /// Exactly two digits.
    TwoDigits,
    /// Decimal number with its point, leading blanks allowed; value in [lo, hi].
    Decimal { lo: f64, hi: f64 },
    /// Leading-decimal-point-assumed mantissa and exponent: `±nnnnn±e`
    /// (mantissa is all but the last two characters).
    AssumedPointExp,
    /// Digits only with an assumed leading decimal point (eccentricity).
    AssumedPoint,
    /// Non-negative integer, leading blanks allowed.
    Integer,
    /// A single digit.
    Digit,
}

const LINE1_FIELDS: &[Field] = &[
    Field {
        name: "catalogue number",
        start: 2,
        end: 7,
        kind: FieldKind::Catalog,
    },
    Field {
        name: "classification",
        start: 7,
        end: 8,
        kind: FieldKind::Classification,
    },
    Field {
        name: "international designator",
        start: 9,
        end: 17,
        kind: FieldKind::Designator,
    },
    Field {
        name: "epoch year",
        start: 18,
        end: 20,
        kind: FieldKind::TwoDigits,
    },
    Field {
        name: "epoch day of year",
        start: 20,
        end: 32,
        kind: FieldKind::Decimal { lo: 1.0, hi: 367.0 },
    },
    Field {
        name: "first derivative of mean motion",
        start: 33,
        end: 43,
        kind: FieldKind::Decimal { lo: -1.0, hi: 1.0 },
    },
    Field {
        name: "second derivative of mean motion",
        start: 44,
        end: 52,
        kind: FieldKind::AssumedPointExp,
    },
    Field {
        name: "BSTAR drag term",
        start: 53,
        end: 61,
        kind: FieldKind::AssumedPointExp,
    },
    Field {
        name: "ephemeris type",
        start: 62,
        end: 63,
        kind: FieldKind::Digit,
    },
    Field {
        name: "element set number",
        start: 64,
        end: 68,
        kind: FieldKind::Integer,
    },
];

const LINE2_FIELDS: &[Field] = &[
    Field {
        name: "catalogue number",
        start: 2,
        end: 7,
        kind: FieldKind::Catalog,
    },
    Field {
        name: "inclination",
        start: 8,
        end: 16,
        kind: FieldKind::Decimal { lo: 0.0, hi: 180.0 },
    },
    Field {
        name: "right ascension of the ascending node",
        start: 17,
        end: 25,
        kind: FieldKind::Decimal { lo: 0.0, hi: 360.0 },
    },
    Field {
        name: "eccentricity",
        start: 26,
        end: 33,
        kind: FieldKind::AssumedPoint,
    },
    Field {
        name: "argument of perigee",
        start: 34,
        end: 42,
        kind: FieldKind::Decimal { lo: 0.0, hi: 360.0 },
    },
    Field {
        name: "mean anomaly",
        start: 43,
        end: 51,
        kind: FieldKind::Decimal { lo: 0.0, hi: 360.0 },
    },
    Field {
        name: "mean motion",
        start: 52,
        end: 63,
        kind: FieldKind::Decimal { lo: 1e-3, hi: 20.0 },
    },
    Field {
        name: "revolution number at epoch",
        start: 63,
        end: 68,
        kind: FieldKind::Integer,
    },
];

/// 0-based columns that must hold a space (the gaps between fields).
const LINE1_SPACES: &[usize] = &[1, 8, 17, 32, 43, 52, 61, 63];
const LINE2_SPACES: &[usize] = &[1, 7, 16, 25, 33, 42, 51];
/// 0-based columns of line 1 where an explicit `+` sign may stand.
const LINE1_PLUS_COLUMNS: &[usize] = &[33, 44, 53];

/// Validate data line `number` (1 or 2) and return it `+`-normalised.
fn validate_data_line(line: &str, number: u8, source: &Path, n: usize) -> Result<String> {
    if !line.is_ascii() {
        return Err(at(
            source,
            n,
            format!("TLE line {number} holds non-ASCII characters"),
        ));
    }
    let len = line.len();
    if len < TLE_LINE_LEN {
        return Err(at(
            source,
            n,
            format!("TLE line {number} is truncated: {len} characters, expected {TLE_LINE_LEN}"),
        ));
    }
    if len > TLE_LINE_LEN {
        return Err(at(
            source,
            n,
            format!("TLE line {number} is too long: {len} characters, expected {TLE_LINE_LEN}"),
        ));
    }
    let b = line.as_bytes();
    // The checksum covers the line as written (a '+' counts 0, as a space does).
    let check = b[TLE_LINE_LEN - 1];
    if !check.is_ascii_digit() {
        return Err(at(
            source,
            n,
            format!(
                "TLE line {number}: checksum column 69 holds {:?}, not a digit",
                check as char
            ),
        ));
    }
    let computed = checksum(b);
    let stated = u32::from(check - b'0');
    if computed != stated {
        return Err(at(
            source,
            n,
            format!(
                "TLE line {number}: bad checksum: computed {computed}, column 69 says {stated}"
            ),
        ));
    }
    let mut norm = b.to_vec();
    if number == 1 {
        for &c in LINE1_PLUS_COLUMNS {
            if norm[c] == b'+' {
                norm[c] = b' ';
            }
        }
    }
    let (spaces, fields) = if number == 1 {
        (LINE1_SPACES, LINE1_FIELDS)
    } else {
        (LINE2_SPACES, LINE2_FIELDS)
    };
    for &c in spaces {
        if norm[c] != b' ' {
            return Err(at(
                source,
                n,
                format!(
                    "TLE line {number}: column {} must be a space between fields, found {:?}",
                    c + 1,
                    norm[c] as char
                ),
            ));
        }
    }
    for f in fields {
        // ASCII was checked, so any byte range is a valid str.
        let text = &line[f.start..f.end];
        let normed = std::str::from_utf8(&norm[f.start..f.end]).unwrap_or(text);
        if let Err(why) = check_field(normed, f.kind) {
            return Err(at(
                source,
                n,
                format!(
                    "TLE line {number}: bad {} (columns {}-{}) {:?}: {why}",
                    f.name,
                    f.start + 1,
                    f.end,
                    text
                ),
            ));
        }
    }
    // Validated as ASCII above.
    Ok(String::from_utf8_lossy(&norm).into_owned())
}

/// Check one field's text; the error says what is expected.
fn check_field(s: &str, kind: FieldKind) -> std::result::Result<(), String> {
    match kind {
        FieldKind::Catalog => parse_catalog(s).map(|_| ()),
        FieldKind::Classification => match s {
            "U" | "C" | "S" => Ok(()),
            _ => Err("expected U, C or S".into()),
        },
        FieldKind::Designator => {
            if s.trim().is_empty() || s.as_bytes()[..2].iter().all(u8::is_ascii_digit) {
                Ok(())
            } else {
                Err("expected blank or a 2-digit launch year first".into())
            }
        }
        FieldKind::TwoDigits => {
            if s.bytes().all(|c| c.is_ascii_digit()) {
                Ok(())
            } else {
                Err("expected two digits".into())
            }
        }
        FieldKind::Decimal { lo, hi } => {
            let t = s.trim();
            let ok_chars = t
                .bytes()
                .all(|c| c.is_ascii_digit() || c == b'.' || c == b'-')
                && t.bytes().any(|c| c.is_ascii_digit());
            let v: f64 = if ok_chars {
                t.parse()
                    .map_err(|_| "expected a decimal number".to_string())?
            } else {
                return Err("expected a decimal number".into());
            };
            if !(lo..=hi).contains(&v) {
                return Err(format!("value {v} is outside [{lo}, {hi}]"));
            }
            Ok(())
        }
        FieldKind::AssumedPointExp => {
            let (mant, exp) = s.split_at(s.len() - 2);
            let m = mant.trim_start();
            let digits = m.strip_prefix('-').unwrap_or(m);
            if digits.is_empty() || !digits.bytes().all(|c| c.is_ascii_digit()) {
                return Err(
                    "expected an assumed-point mantissa such as ' 12345' or '-12345'".into(),
                );
            }
            let eb = exp.as_bytes();
            // The sign column may not be blank: the crate parses "-4"/"+0"/"00" only.
            if !((matches!(eb[0], b'-' | b'+') || eb[0].is_ascii_digit()) && eb[1].is_ascii_digit())
            {
                return Err("expected an exponent such as '-4' or '+0'".into());
            }
            Ok(())
        }
        FieldKind::AssumedPoint => {
            if s.bytes().all(|c| c.is_ascii_digit()) {
                Ok(())
            } else {
                Err("expected digits (decimal point assumed)".into())
            }
        }
        FieldKind::Integer => {
            let t = s.trim_start();
            if !t.is_empty() && t.bytes().all(|c| c.is_ascii_digit()) {
                Ok(())
            } else {
                Err("expected a non-negative integer".into())
            }
        }
        FieldKind::Digit => {
            if s.bytes().all(|c| c.is_ascii_digit()) {
                Ok(())
            } else {
                Err("expected a digit".into())
            }
        }
    }
}

/// A catalogue number in the classic 5-digit or the Alpha-5 form.
pub fn parse_catalog(s: &str) -> std::result::Result<u64, String> {
    let t = s.trim_start();
    let b = t.as_bytes();
    let bad = || "expected a 5-digit or Alpha-5 catalogue number".to_string();
    let (head, rest) = match b.first() {
        Some(c) if c.is_ascii_digit() => (0u64, t),
        Some(&c @ b'A'..=b'Z') if c != b'I' && c != b'O' && b.len() == 5 => {
            // Alpha-5: A=10 … H=17, J=18 … N=22, P=23 … Z=33 (I and O skipped).
            let v = match c {
                b'A'..=b'H' => c - b'A' + 10,
                b'J'..=b'N' => c - b'J' + 18,
                _ => c - b'P' + 23,
            };
            (u64::from(v) * 10_000, &t[1..])
        }
        _ => return Err(bad()),
    };
    if rest.is_empty() || !rest.bytes().all(|c| c.is_ascii_digit()) {
        return Err(bad());
    }
    rest.parse::<u64>().map(|v| head + v).map_err(|_| bad())
}

/// Line 1 and line 2 must describe the same object.
fn check_same_catalog(l1: &str, l2: &str, source: &Path, n: usize) -> Result<()> {
    let a = parse_catalog(&l1[2..7]).map_err(|e| at(source, n, e))?;
    let b = parse_catalog(&l2[2..7]).map_err(|e| at(source, n, e))?;
    if a != b {
        return Err(at(
            source,
            n,
            format!("TLE line 2 is for catalogue number {b} but its line 1 is for {a}"),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const L1: &str = "1 25544U 98067A   17001.10660880  .00001073  00000-0  23630-4 0  9997";
    const L2: &str = "2 25544  51.6423 151.2131 0007045  39.8224 315.5565 15.53964187 35761";
    const P1: &str = "1 25544U 98067A   17023.63312707 +.00004251 +00000-0 +71414-4 0  9995";
    const P2: &str = "2 25544 051.6447 038.9362 0007650 112.0743 353.1241 15.54132975039278";

    fn p() -> &'static Path {
        Path::new("test.tle")
    }

    #[test]
    fn checksum_of_known_lines() {
        for l in [L1, L2, P1, P2] {
            let b = l.as_bytes();
            assert_eq!(checksum(b), u32::from(b[68] - b'0'), "{l}");
        }
    }

    #[test]
    fn two_line_and_three_line_with_blanks_and_crlf() {
        let text = format!(
            "\r\n{L1}\r\n{L2}\r\n\r\nISS (ZARYA)\r\n{P1}  \r\n\r\n{P2}\r\n0 ISS\n{L1}\n{L2}\n\n"
        );
        let sets = parse_tle_text(&text, p()).unwrap();
        assert_eq!(sets.len(), 3);
        assert_eq!(sets[0].name, None);
        assert_eq!(sets[0].line, 2);
        assert_eq!(sets[1].name.as_deref(), Some("ISS (ZARYA)"));
        assert_eq!(sets[1].line, 6);
        assert_eq!(sets[2].name.as_deref(), Some("ISS"));
    }

    #[test]
    fn plus_signs_are_normalised() {
        let sets = parse_tle_text(&format!("{P1}\n{P2}\n"), p()).unwrap();
        assert_eq!(
            sets[0].line1,
            "1 25544U 98067A   17023.63312707  .00004251  00000-0  71414-4 0  9995"
        );
        assert_eq!(sets[0].line2, P2);
    }

    #[test]
    fn bad_checksum_names_file_and_line() {
        let bad = format!("{}8", &L2[..68]);
        let e = parse_tle_text(&format!("ISS\n{L1}\n{bad}\n"), p())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("test.tle") && e.contains("line 3") && e.contains("checksum"),
            "{e}"
        );
        let dot = format!("{}.", &L1[..68]);
        let e = parse_tle_text(&format!("{dot}\n{L2}\n"), p())
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 1") && e.contains("not a digit"), "{e}");
    }

    #[test]
    fn truncated_and_long_lines() {
        let e = parse_tle_text(&format!("{}\n{L2}\n", &L1[..50]), p())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 1") && e.contains("truncated") && e.contains("50"),
            "{e}"
        );
        let e = parse_tle_text(&format!("{L1}\n{L2}0\n"), p())
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2") && e.contains("too long"), "{e}");
        let e = parse_tle_text(&format!("ISS\n{L1}\n"), p())
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2") && e.contains("not followed"), "{e}");
        let e = parse_tle_text("ISS\n", p()).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("not followed"), "{e}");
    }

    #[test]
    fn wrong_line_numbers() {
        let e = parse_tle_text(&format!("{L2}\n{L1}\n"), p())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 1") && e.contains("without a line 1"),
            "{e}"
        );
        let e = parse_tle_text(&format!("{L1}\n{L1}\n"), p())
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2") && e.contains("another line 1"), "{e}");
        let e = parse_tle_text(&format!("A\nB\n{L1}\n{L2}\n"), p())
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2") && e.contains("name line 1"), "{e}");
    }

    #[test]
    fn bad_fields_are_named() {
        // Inclination "51.6x23" with a checksum fixed up so only the field is wrong.
        let mut l2 = L2.as_bytes().to_vec();
        l2[12] = b'x';
        l2[68] = b'0' + checksum(&l2) as u8;
        let l2 = String::from_utf8(l2).unwrap();
        let e = parse_tle_text(&format!("{L1}\n{l2}\n"), p())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 2") && e.contains("inclination") && e.contains("columns 9-16"),
            "{e}"
        );
        // Mismatched catalogue numbers.
        let mut l2 = L2.as_bytes().to_vec();
        l2[6] = b'5';
        l2[68] = b'0' + checksum(&l2) as u8;
        let l2 = String::from_utf8(l2).unwrap();
        let e = parse_tle_text(&format!("{L1}\n{l2}\n"), p())
            .unwrap_err()
            .to_string();
        assert!(e.contains("25545") && e.contains("25544"), "{e}");
        // Non-ASCII.
        let e = parse_tle_text(&format!("{}é\n{L2}\n", &L1[..67]), p())
            .unwrap_err()
            .to_string();
        assert!(e.contains("non-ASCII"), "{e}");
    }

    #[test]
    fn alpha5_catalogue_numbers() {
        assert_eq!(parse_catalog("25544"), Ok(25544));
        assert_eq!(parse_catalog("A0001"), Ok(100_001));
        assert_eq!(parse_catalog("J2931"), Ok(182_931));
        assert_eq!(parse_catalog("Z9999"), Ok(339_999));
        assert!(parse_catalog("I0001").is_err());
        assert!(parse_catalog("25x44").is_err());
    }
}
