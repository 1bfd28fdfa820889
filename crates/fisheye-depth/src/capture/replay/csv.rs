//! The `data.csv` index of an ASL / `EuRoC` / TUM VI camera folder:
//! `#timestamp [ns],filename`, one frame a line.

/// One frame named by `data.csv`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CsvRow {
    /// Line number in the file, from 1.
    pub line: usize,
    pub timestamp_ns: u64,
    /// The image's file name, relative to the `data/` folder beside `data.csv`.
    pub file_name: String,
}

/// A malformed `data.csv` line.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("line {line}: expected {expected}, found `{found}`")]
pub struct CsvError {
    pub line: usize,
    pub expected: &'static str,
    pub found: String,
}

/// Parses a `data.csv`. Tolerates `#` comment lines, one header line without `#`, spaces
/// around fields, CRLF line ends and blank lines. Extra columns are ignored (some tools add
/// exposure columns).
pub fn parse_data_csv(text: &[u8]) -> Result<Vec<CsvRow>, CsvError> {
    let mut rows = Vec::new();
    let mut seen_content = false;
    for (index, raw_line) in text.split(|&byte| byte == b'\n').enumerate() {
        let line = index + 1;
        let Ok(text_line) = std::str::from_utf8(raw_line) else {
            return Err(CsvError {
                line,
                expected: "UTF-8 text",
                found: String::from_utf8_lossy(raw_line).into_owned(),
            });
        };
        let text_line = text_line.trim();
        if text_line.is_empty() || text_line.starts_with('#') {
            continue;
        }
        let first_content = !seen_content;
        seen_content = true;
        let mut fields = text_line.split(',').map(str::trim);
        let timestamp_field = fields.next().unwrap_or_default();
        let Ok(timestamp_ns) = timestamp_field.parse::<u64>() else {
            // A header line without `#` (e.g. `timestamp,filename`) is allowed once, first.
            if first_content && !timestamp_field.starts_with(|c: char| c.is_ascii_digit()) {
                continue;
            }
            return Err(CsvError {
                line,
                expected: "a timestamp in nanoseconds (unsigned integer) in the first column",
                found: truncate(text_line),
            });
        };
        let file_name = fields.next().unwrap_or_default();
        if file_name.is_empty() {
            return Err(CsvError {
                line,
                expected: "`timestamp_ns,filename`",
                found: truncate(text_line),
            });
        }
        rows.push(CsvRow {
            line,
            timestamp_ns,
            file_name: file_name.to_owned(),
        });
    }
    Ok(rows)
}

/// Keeps error messages short for garbage input.
fn truncate(text: &str) -> String {
    const MAX_CHARS: usize = 80;
    if text.chars().count() <= MAX_CHARS {
        text.to_owned()
    } else {
        let mut short: String = text.chars().take(MAX_CHARS).collect();
        short.push_str("...");
        short
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn reads_euroc_layout_with_crlf_spaces_and_blank_tail() {
        let text = b"#timestamp [ns],filename\r\n1403636579763555584, 1403636579763555584.png\r\n \
                     1403636579813555456 ,b.png\r\n\r\n\n";
        let rows = parse_data_csv(text).unwrap();
        assert_eq!(
            rows,
            vec![
                CsvRow {
                    line: 2,
                    timestamp_ns: 1_403_636_579_763_555_584,
                    file_name: "1403636579763555584.png".into()
                },
                CsvRow {
                    line: 3,
                    timestamp_ns: 1_403_636_579_813_555_456,
                    file_name: "b.png".into()
                },
            ]
        );
    }

    #[test]
    fn accepts_one_plain_header_line() {
        let rows = parse_data_csv(b"timestamp,filename\n5,a.png\n").unwrap();
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].timestamp_ns, 5);
    }

    #[test]
    fn names_the_line_of_a_malformed_row() {
        let error = parse_data_csv(b"#h\n1,a.png\nnot-a-number,b.png\n").unwrap_err();
        assert_eq!(error.line, 3);
        let error = parse_data_csv(b"1,a.png\n2\n").unwrap_err();
        assert_eq!(error.line, 2);
        let error = parse_data_csv(b"1,a.png\n-5,b.png\n").unwrap_err();
        assert_eq!(error.line, 2);
    }
}
