//! CSV tables with a header line: typed rows written in one place and read back by column name.
//!
//! Every table is standard CSV (RFC 4180 with `\n` line ends), written and read by the `csv`
//! crate: a field that holds a comma, a quote or a line end is quoted, with its quotes doubled,
//! and every other field is written as it is, so a table none of whose fields needs quoting
//! is plain comma-separated text. A reader refuses a row whose number of fields is not the
//! header's, naming the file and the line, so a field that lost or gained a comma is never
//! read as another column.
//!
//! Numbers are written with Rust's shortest round-trip formatting, so a value read back is bit
//! for bit the one written, and the text of a file is a pure function of its values. An optional
//! value is an empty field.

use super::DirError;
use std::fmt::Write as _;
use std::io;
use std::path::Path;
use std::str::FromStr;

/// One row type of a table.
pub trait Row: Sized {
    /// The column names, in file order.
    const COLUMNS: &'static [&'static str];

    /// Columns a file of an earlier version may lack (they read as empty).
    const OPTIONAL: &'static [&'static str] = &[];

    /// Write this row's fields, in column order.
    fn write(&self, f: &mut Fields<'_>);

    /// Parse a row; `r.get(k)` reads the value of column `COLUMNS[k]`.
    fn read(r: &Record<'_>) -> Result<Self, DirError>;
}

/// The header line of `R`'s table (without the line end). Column names are plain words, so
/// none is quoted.
pub fn header<R: Row>() -> String {
    R::COLUMNS.join(",")
}

/// A CSV writer of the tables' dialect into `w`. It checks that every record has as many
/// fields as the first (the header), so a row type that writes too few or too many fields
/// fails instead of writing a table that reads back wrong.
pub(super) fn writer<W: io::Write>(w: W) -> csv::Writer<W> {
    csv::WriterBuilder::new()
        .has_headers(false)
        .flexible(false)
        .terminator(csv::Terminator::Any(b'\n'))
        .quote_style(csv::QuoteStyle::Necessary)
        .from_writer(w)
}

/// Writes rows of `R` into a CSV writer: the header first, then one record per row.
#[derive(Debug)]
pub(super) struct TableWriter<W: io::Write> {
    csv: csv::Writer<W>,
    record: csv::StringRecord,
    text: String,
}

impl<W: io::Write> TableWriter<W> {
    /// A writer of `R`'s table into `w`; the header is written (into the CSV writer's buffer).
    pub(super) fn new<R: Row>(w: W) -> io::Result<Self> {
        Self::keyed::<R>(w, &[])
    }

    /// A writer of `R`'s table led by the columns `keys` (names chosen at run time, such as a
    /// sweep's keys); the header is written (into the CSV writer's buffer).
    pub(super) fn keyed<R: Row>(w: W, keys: &[String]) -> io::Result<Self> {
        let mut csv = writer(w);
        let mut head = csv::StringRecord::new();
        for k in keys {
            head.push_field(k);
        }
        for c in R::COLUMNS {
            head.push_field(c);
        }
        csv.write_record(&head)?;
        Ok(Self {
            csv,
            record: csv::StringRecord::new(),
            text: String::new(),
        })
    }

    /// Write one row (into the CSV writer's buffer).
    pub(super) fn row<R: Row>(&mut self, row: &R) -> io::Result<()> {
        self.keyed_row(&[], row)
    }

    /// Write one row led by the values of the writer's key columns (into the CSV writer's
    /// buffer).
    pub(super) fn keyed_row<R: Row>(&mut self, keys: &[String], row: &R) -> io::Result<()> {
        self.record.clear();
        for k in keys {
            self.record.push_field(k);
        }
        row.write(&mut Fields {
            record: &mut self.record,
            text: &mut self.text,
        });
        self.csv.write_record(&self.record)?;
        Ok(())
    }

    /// Flush the CSV writer's buffer and the writer under it.
    pub(super) fn flush(&mut self) -> io::Result<()> {
        self.csv.flush()
    }

    /// Flush, and give back the writer under it.
    pub(super) fn into_inner(self) -> io::Result<W> {
        self.csv.into_inner().map_err(|e| e.into_error())
    }
}

/// A whole table: the header and one line per row. (Writing into memory fails only where a
/// row type writes another number of fields than its columns.)
pub fn table<'a, R: Row + 'a>(rows: impl IntoIterator<Item = &'a R>) -> io::Result<String> {
    let mut w = TableWriter::new::<R>(Vec::new())?;
    for r in rows {
        w.row(r)?;
    }
    String::from_utf8(w.into_inner()?).map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e))
}

/// The fields of one row being written.
#[derive(Debug)]
pub struct Fields<'a> {
    record: &'a mut csv::StringRecord,
    text: &'a mut String,
}

impl Fields<'_> {
    /// Append `v` as the next field.
    pub fn push(&mut self, v: impl std::fmt::Display) -> &mut Self {
        self.text.clear();
        let _ = write!(self.text, "{v}");
        self.record.push_field(self.text);
        self
    }

    /// Append an optional number as the next field (empty if none).
    pub fn opt(&mut self, v: Option<f64>) -> &mut Self {
        match v {
            Some(v) => self.push(v),
            None => self.push(""),
        }
    }
}

/// One data line of a table, its fields found by column name.
#[derive(Debug)]
pub struct Record<'a> {
    file: &'a str,
    line: usize,
    fields: Vec<&'a str>,
    /// Position in `fields` of each of the row type's columns.
    index: &'a [usize],
    columns: &'static [&'static str],
}

impl Record<'_> {
    fn raw(&self, k: usize) -> Result<&str, DirError> {
        let column = self.columns.get(k).copied().unwrap_or("?");
        self.index
            .get(k)
            .and_then(|&i| self.fields.get(i).copied())
            .ok_or_else(|| self.bad(column, "is missing"))
    }

    fn bad(&self, column: &str, why: &str) -> DirError {
        DirError::Parse {
            file: self.file.to_string(),
            line: self.line,
            what: format!("column `{column}` {why}"),
        }
    }

    /// The value of column `COLUMNS[k]`.
    pub fn get<T: FromStr>(&self, k: usize) -> Result<T, DirError> {
        let v = self.raw(k)?;
        v.parse()
            .map_err(|_| self.bad(self.columns[k], &format!("holds `{v}`, not a number")))
    }

    /// The value of column `COLUMNS[k]`, `None` if the field is empty (or the column is an
    /// optional one the file lacks).
    pub fn opt<T: FromStr>(&self, k: usize) -> Result<Option<T>, DirError> {
        if self.index.get(k) == Some(&usize::MAX) || self.raw(k)?.is_empty() {
            Ok(None)
        } else {
            self.get(k).map(Some)
        }
    }

    /// The text of column `COLUMNS[k]`.
    pub fn text(&self, k: usize) -> Result<String, DirError> {
        self.raw(k).map(str::to_string)
    }

    /// The value of column `COLUMNS[k]` that `from` reads from its text; where `from` gives
    /// `None`, an error saying the field holds no `what` ("a method").
    pub fn named<T>(
        &self,
        k: usize,
        what: &str,
        from: impl FnOnce(&str) -> Option<T>,
    ) -> Result<T, DirError> {
        let v = self.raw(k)?;
        from(v).ok_or_else(|| self.bad(self.columns[k], &format!("holds `{v}`, not {what}")))
    }
}

/// Parse the table `text` (named `file` in messages) into rows of `R`. Columns are found by
/// name, so extra columns and another column order are read alike; a missing column, a row
/// with more or fewer fields than the header, or a bad number is an error naming the file and
/// the line (and the column). Blank lines are skipped.
pub fn parse<R: Row>(file: &str, text: &str) -> Result<Vec<R>, DirError> {
    Ok(parse_keyed(file, text, &[])?
        .into_iter()
        .map(|(_, r)| r)
        .collect())
}

/// [`parse`] of a table led by the columns `keys` (found by name, as every column is): each
/// row with the text of its key columns.
pub fn parse_keyed<R: Row>(
    file: &str,
    text: &str,
    keys: &[String],
) -> Result<Vec<(Vec<String>, R)>, DirError> {
    let bad = |line: usize, what: String| DirError::Parse {
        file: file.to_string(),
        line,
        what,
    };
    // The line a record starts on, counted forward from the last one asked (the csv crate's
    // own line count leaves out blank lines).
    let mut at = (0usize, 1usize);
    let mut line_of = |pos: Option<&csv::Position>| {
        let byte = pos.map_or(0, |p| usize::try_from(p.byte()).unwrap_or(usize::MAX));
        let mut byte = byte.min(text.len()).max(at.0);
        // A record's position is where the reader started looking for it: before the blank
        // lines it skipped (no record starts with a line end).
        while matches!(text.as_bytes().get(byte), Some(b'\n' | b'\r')) {
            byte += 1;
        }
        at.1 += text.as_bytes()[at.0..byte]
            .iter()
            .filter(|&&b| b == b'\n')
            .count();
        at.0 = byte;
        at.1
    };
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(text.as_bytes());
    let mut records = reader.records();
    let head = match records.next() {
        Some(Ok(h)) => h,
        Some(Err(e)) => return Err(bad(1, format!("not CSV: {e}"))),
        None => csv::StringRecord::new(),
    };
    let index: Vec<usize> = R::COLUMNS
        .iter()
        .map(|c| match head.iter().position(|h| h == *c) {
            Some(i) => Ok(i),
            None if R::OPTIONAL.contains(c) => Ok(usize::MAX),
            None => Err(bad(1, format!("the header has no column `{c}`"))),
        })
        .collect::<Result<_, _>>()?;
    let key_index: Vec<usize> = keys
        .iter()
        .map(|c| {
            head.iter()
                .position(|h| h == c)
                .ok_or_else(|| bad(1, format!("the header has no column `{c}`")))
        })
        .collect::<Result<_, _>>()?;
    let mut rows = Vec::new();
    for record in records {
        let record = match record {
            Ok(r) => r,
            Err(e) => {
                let line = line_of(e.position());
                return Err(bad(line, format!("not CSV: {e}")));
            }
        };
        let line = line_of(record.position());
        if record.len() != head.len() {
            return Err(bad(
                line,
                format!(
                    "{} field(s), the header has {}: a field lost or gained a separator",
                    record.len(),
                    head.len()
                ),
            ));
        }
        let r = Record {
            file,
            line,
            fields: record.iter().collect(),
            index: &index,
            columns: R::COLUMNS,
        };
        let key_values = key_index.iter().map(|&i| record[i].to_string()).collect();
        rows.push((key_values, R::read(&r)?));
    }
    Ok(rows)
}

/// Read the table `name` in `dir`.
pub fn read<R: Row>(dir: &Path, name: &str) -> Result<Vec<R>, DirError> {
    read_keyed(dir, name, &[]).map(|rows| rows.into_iter().map(|(_, r)| r).collect())
}

/// Read the table `name` in `dir`, led by the columns `keys` ([`parse_keyed`]).
pub fn read_keyed<R: Row>(
    dir: &Path,
    name: &str,
    keys: &[String],
) -> Result<Vec<(Vec<String>, R)>, DirError> {
    let path = dir.join(name);
    let text = std::fs::read_to_string(&path).map_err(|cause| DirError::Io { path, cause })?;
    parse_keyed(name, &text, keys)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq)]
    struct Two {
        a: u32,
        b: Option<f64>,
    }

    impl Row for Two {
        const COLUMNS: &'static [&'static str] = &["a", "b"];
        fn write(&self, f: &mut Fields<'_>) {
            f.push(self.a).opt(self.b);
        }
        fn read(r: &Record<'_>) -> Result<Self, DirError> {
            Ok(Two {
                a: r.get(0)?,
                b: r.opt(1)?,
            })
        }
    }

    /// A row with a text field.
    #[derive(Debug, PartialEq)]
    struct Said {
        n: u32,
        text: String,
        m: u32,
    }

    impl Row for Said {
        const COLUMNS: &'static [&'static str] = &["n", "text", "m"];
        fn write(&self, f: &mut Fields<'_>) {
            f.push(self.n).push(&self.text).push(self.m);
        }
        fn read(r: &Record<'_>) -> Result<Self, DirError> {
            Ok(Said {
                n: r.get(0)?,
                text: r.text(1)?,
                m: r.get(2)?,
            })
        }
    }

    #[test]
    fn keyed_rows_lead_with_their_keys_and_read_back() {
        let dir = std::env::temp_dir().join(format!("fimrh-keyed-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let keys = ["planner.horizon".to_string(), "world.noise_var".to_string()];
        let a = ["3".to_string(), "[2.0, 5.0]".to_string()];
        let b = ["5".to_string(), String::new()];
        let rows = [
            (&a[..], &Two { a: 1, b: Some(0.5) }),
            (&b[..], &Two { a: 2, b: None }),
        ];
        super::super::write_keyed_table(&dir, "k.csv", &keys, rows).expect("write");
        let text = std::fs::read_to_string(dir.join("k.csv")).expect("read");
        assert_eq!(
            text,
            "planner.horizon,world.noise_var,a,b\n3,\"[2.0, 5.0]\",1,0.5\n5,,2,\n"
        );
        let back: Vec<(Vec<String>, Two)> = read_keyed(&dir, "k.csv", &keys).expect("read");
        assert_eq!(back[0], (a.to_vec(), Two { a: 1, b: Some(0.5) }));
        assert_eq!(back[1], (b.to_vec(), Two { a: 2, b: None }));
        // Read without the keys, it is the plain table; asked for a key it lacks, refused.
        let plain: Vec<Two> = read(&dir, "k.csv").expect("plain");
        assert_eq!(plain.len(), 2);
        let e = read_keyed::<Two>(&dir, "k.csv", &["planner.beam".to_string()])
            .expect_err("no such column");
        assert!(e.to_string().contains("no column `planner.beam`"), "{e}");
        // Without keys it writes what write_table writes.
        super::super::write_keyed_table::<Two>(
            &dir,
            "k.csv",
            &[],
            [(&[][..], &Two { a: 1, b: None })],
        )
        .expect("write");
        super::super::write_table(&dir, "t.csv", [&Two { a: 1, b: None }]).expect("write");
        assert_eq!(
            std::fs::read(dir.join("k.csv")).expect("k"),
            std::fs::read(dir.join("t.csv")).expect("t")
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn rows_round_trip_and_are_found_by_name() {
        let rows = [
            Two {
                a: 1,
                b: Some(0.1 + 0.2),
            },
            Two { a: 2, b: None },
        ];
        let text = table(&rows).expect("table");
        assert_eq!(text, "a,b\n1,0.30000000000000004\n2,\n");
        assert_eq!(parse::<Two>("t.csv", &text).expect("parse"), rows);
        // Another order and an extra column.
        let other = "x,b,a\n9,,2\n";
        assert_eq!(
            parse::<Two>("t.csv", other).expect("parse"),
            [Two { a: 2, b: None }]
        );
        // Blank lines are skipped.
        assert_eq!(
            parse::<Two>("t.csv", "a,b\n\n3,\n\n").expect("parse"),
            [Two { a: 3, b: None }]
        );
    }

    /// A field with a comma, a quote or a line end is quoted as RFC 4180 says (the field in
    /// quotes, each quote doubled) and read back whole; the other fields are not quoted.
    #[test]
    fn a_field_with_a_comma_or_a_quote_round_trips() {
        let rows = [
            Said {
                n: 1,
                text: "killed, as it did not leave when told (\"SIGTERM\")".into(),
                m: 2,
            },
            Said {
                n: 3,
                text: "two\nlines".into(),
                m: 4,
            },
            Said {
                n: 5,
                text: "plain (no separator)".into(),
                m: 6,
            },
        ];
        let text = table(&rows).expect("table");
        assert_eq!(
            text,
            "n,text,m\n\
             1,\"killed, as it did not leave when told (\"\"SIGTERM\"\")\",2\n\
             3,\"two\nlines\",4\n\
             5,plain (no separator),6\n"
        );
        assert_eq!(parse::<Said>("s.csv", &text).expect("parse"), rows);
        // A quoted field that spans lines does not shift the line numbers of the rows after it.
        let e = parse::<Said>("s.csv", &format!("{text}x,y,7\n")).expect_err("bad number");
        assert_eq!(
            e.to_string(),
            "s.csv line 6: column `n` holds `x`, not a number"
        );
    }

    /// A row with more or fewer fields than the header is refused, naming the file and the
    /// line, rather than read as other columns.
    #[test]
    fn a_row_with_the_wrong_number_of_fields_is_refused() {
        // The unquoted comma of an old writer: five fields under a three-column header.
        let e = parse::<Said>("events.csv", "n,text,m\n1,a,2\n3,killed, as told,4\n")
            .expect_err("too many fields");
        assert_eq!(
            e.to_string(),
            "events.csv line 3: 4 field(s), the header has 3: a field lost or gained a separator"
        );
        let e = parse::<Two>("t.csv", "a,b\n1,2\n\n1\n").expect_err("too few fields");
        assert_eq!(
            e.to_string(),
            "t.csv line 4: 1 field(s), the header has 2: a field lost or gained a separator"
        );
        // An extra column is read only where the header names it.
        let e = parse::<Two>("t.csv", "a,b\n1,2,3\n").expect_err("a field beyond the header");
        assert!(e.to_string().starts_with("t.csv line 2: 3 field(s)"), "{e}");
    }

    #[test]
    fn errors_name_the_file_line_and_column() {
        let e = parse::<Two>("t.csv", "a\n1\n").expect_err("no column b");
        assert_eq!(e.to_string(), "t.csv line 1: the header has no column `b`");
        let e = parse::<Two>("t.csv", "").expect_err("no header");
        assert_eq!(e.to_string(), "t.csv line 1: the header has no column `a`");
        let e = parse::<Two>("t.csv", "a,b\n1,2\nx,3\n").expect_err("bad number");
        assert_eq!(
            e.to_string(),
            "t.csv line 3: column `a` holds `x`, not a number"
        );
        let r = Record {
            file: "t.csv",
            line: 4,
            fields: vec!["dp", "x"],
            index: &[0, 1],
            columns: &["method", "other"],
        };
        let name = |v: &str| (v == "dp").then_some(7);
        assert_eq!(r.named(0, "a method", name).expect("dp"), 7);
        let e = r.named(1, "a method", name).expect_err("x");
        assert_eq!(
            e.to_string(),
            "t.csv line 4: column `other` holds `x`, not a method"
        );
    }

    /// A row type that writes another number of fields than its columns fails to write.
    #[test]
    fn a_row_type_that_writes_too_few_fields_fails() {
        struct Short;
        impl Row for Short {
            const COLUMNS: &'static [&'static str] = &["a", "b"];
            fn write(&self, f: &mut Fields<'_>) {
                f.push(1);
            }
            fn read(_: &Record<'_>) -> Result<Self, DirError> {
                Ok(Short)
            }
        }
        assert!(table(&[Short]).is_err());
    }
}
