//! CSV tables with a header line: typed rows written in one place and read back by column name.
//!
//! Numbers are written with Rust's shortest round-trip formatting, so a value read back is bit
//! for bit the one written, and the text of a file is a pure function of its values. An optional
//! value is an empty field.

use super::DirError;
use std::fmt::Write as _;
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

/// The header line of `R`'s table (without the line end).
pub fn header<R: Row>() -> String {
    R::COLUMNS.join(",")
}

/// A whole table: the header and one line per row.
pub fn table<'a, R: Row + 'a>(rows: impl IntoIterator<Item = &'a R>) -> String {
    let mut s = header::<R>();
    s.push('\n');
    for r in rows {
        line(r, &mut s);
    }
    s
}

/// Append one row's line (with its line end) to `out`.
pub fn line<R: Row>(row: &R, out: &mut String) {
    row.write(&mut Fields { out, n: 0 });
    out.push('\n');
}

/// The fields of one line being written.
#[derive(Debug)]
pub struct Fields<'a> {
    out: &'a mut String,
    n: usize,
}

impl Fields<'_> {
    /// Append `v` as the next field.
    pub fn push(&mut self, v: impl std::fmt::Display) -> &mut Self {
        if self.n > 0 {
            self.out.push(',');
        }
        self.n += 1;
        let _ = write!(self.out, "{v}");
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
/// name, so extra columns and another column order are read alike; a missing column, a short
/// line or a bad number is an error naming the file, the line and the column.
pub fn parse<R: Row>(file: &str, text: &str) -> Result<Vec<R>, DirError> {
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let index: Vec<usize> = R::COLUMNS
        .iter()
        .map(|c| match head.iter().position(|h| h == c) {
            Some(i) => Ok(i),
            None if R::OPTIONAL.contains(c) => Ok(usize::MAX),
            None => Err(DirError::Parse {
                file: file.to_string(),
                line: 1,
                what: format!("the header has no column `{c}`"),
            }),
        })
        .collect::<Result<_, _>>()?;
    let mut rows = Vec::new();
    for (n, l) in lines.enumerate() {
        if l.is_empty() {
            continue;
        }
        let r = Record {
            file,
            line: n + 2,
            fields: l.split(',').collect(),
            index: &index,
            columns: R::COLUMNS,
        };
        rows.push(R::read(&r)?);
    }
    Ok(rows)
}

/// Read the table `name` in `dir`.
pub fn read<R: Row>(dir: &Path, name: &str) -> Result<Vec<R>, DirError> {
    let path = dir.join(name);
    let text = std::fs::read_to_string(&path).map_err(|source| DirError::Io { path, source })?;
    parse(name, &text)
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

    #[test]
    fn rows_round_trip_and_are_found_by_name() {
        let rows = [
            Two {
                a: 1,
                b: Some(0.1 + 0.2),
            },
            Two { a: 2, b: None },
        ];
        let text = table(&rows);
        assert_eq!(text, "a,b\n1,0.30000000000000004\n2,\n");
        assert_eq!(parse::<Two>("t.csv", &text).expect("parse"), rows);
        // Another order and an extra column.
        let other = "x,b,a\n9,,2\n";
        assert_eq!(
            parse::<Two>("t.csv", other).expect("parse"),
            [Two { a: 2, b: None }]
        );
    }

    #[test]
    fn errors_name_the_file_line_and_column() {
        let e = parse::<Two>("t.csv", "a\n1\n").expect_err("no column b");
        assert_eq!(e.to_string(), "t.csv line 1: the header has no column `b`");
        let e = parse::<Two>("t.csv", "a,b\n1,2\nx,3\n").expect_err("bad number");
        assert_eq!(
            e.to_string(),
            "t.csv line 3: column `a` holds `x`, not a number"
        );
        let e = parse::<Two>("t.csv", "a,b\n1\n").expect_err("short line");
        assert_eq!(e.to_string(), "t.csv line 2: column `b` is missing");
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
}
