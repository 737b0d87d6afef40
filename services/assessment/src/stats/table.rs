//! Long-format study tables (one row per observation: subject, factor levels, value), read
//! from CSV or built from stored scores, and the checks every test needs before it runs:
//! unknown columns, empty or non-finite values, factors with one level, subjects missing a
//! cell, duplicated cells.
//!
//! Level order. R orders a factor's levels with `sort(unique(x))`; we do the same, with one
//! rule R applies only to numeric columns: when every level of a factor parses as a finite
//! number the levels are ordered numerically ("0.5" < "1" < "2.5" < "10"), otherwise by byte
//! order (R's order in the C locale). The order decides which level is `x` in a t-test and the
//! order of pairwise comparisons; ANOVA results do not depend on it.

use std::collections::{BTreeMap, HashMap};

use dyad_kit::Error;

/// Most rows a table may have (bounds memory; a study has thousands).
pub const MAX_ROWS: usize = 2_000_000;
/// Most factors of a table.
pub const MAX_FACTORS: usize = 8;

/// One observation.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// The participant (the unit the within-subject factors are repeated on).
    pub subject: String,
    /// One level per factor of the table, in the table's factor order.
    pub levels: Vec<String>,
    /// The observed value; always finite.
    pub value: f64,
}

/// A validated long-format table.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LongTable {
    factors: Vec<String>,
    rows: Vec<Row>,
}

/// What to do when a subject has more than one row in a cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Duplicates {
    /// Refuse the table, naming the subject and the cell (the default).
    #[default]
    Refuse,
    /// Use the mean of the subject's rows in that cell (opt-in: e.g. repeated trials of one
    /// condition). The tests then see one value per subject and cell, as `aggregate(mean)`
    /// before `ezANOVA` would give.
    Mean,
}

impl LongTable {
    /// Checks and wraps a table: factor names unique and non-empty, every row with one
    /// non-empty level per factor, a non-empty subject and a finite value.
    pub fn new(factors: Vec<String>, rows: Vec<Row>) -> Result<Self, Error> {
        if factors.len() > MAX_FACTORS {
            return Err(Error::invalid(
                "factors",
                factors.len(),
                &format!("at most {MAX_FACTORS} factors"),
            ));
        }
        if rows.len() > MAX_ROWS {
            return Err(Error::invalid(
                "rows",
                rows.len(),
                &format!("at most {MAX_ROWS} rows"),
            ));
        }
        for (i, f) in factors.iter().enumerate() {
            if f.trim().is_empty() {
                return Err(Error::invalid(
                    &format!("factors[{i}]"),
                    "\"\"",
                    "a factor needs a name",
                ));
            }
            if factors[..i].contains(f) {
                return Err(Error::invalid(
                    &format!("factors[{i}]"),
                    format!("{f:?}"),
                    "factor names must be unique",
                ));
            }
        }
        for (i, r) in rows.iter().enumerate() {
            if r.subject.is_empty() {
                return Err(Error::invalid(
                    &format!("rows[{i}].subject"),
                    "\"\"",
                    "every row needs a subject",
                ));
            }
            if r.levels.len() != factors.len() {
                return Err(Error::invalid(
                    &format!("rows[{i}].levels"),
                    r.levels.len(),
                    &format!("need one level per factor ({})", factors.len()),
                ));
            }
            if let Some(j) = r.levels.iter().position(|l| l.is_empty()) {
                return Err(Error::invalid(
                    &format!("rows[{i}].levels[{j}]"),
                    "\"\"",
                    &format!("empty level of factor {:?}", factors[j]),
                ));
            }
            if !r.value.is_finite() {
                return Err(Error::invalid(
                    &format!("rows[{i}].value"),
                    r.value,
                    "values must be finite",
                ));
            }
        }
        Ok(LongTable { factors, rows })
    }

    pub fn factors(&self) -> &[String] {
        &self.factors
    }

    pub fn rows(&self) -> &[Row] {
        &self.rows
    }

    /// Index of a factor by name; an unknown name lists the known ones.
    pub fn factor_index(&self, name: &str) -> Result<usize, Error> {
        self.factors.iter().position(|f| f == name).ok_or_else(|| {
            Error::invalid(
                "factor",
                format!("{name:?}"),
                &format!("unknown factor; the table has {:?}", self.factors),
            )
        })
    }

    /// The distinct levels of factor `i`, in the documented order.
    pub fn levels(&self, i: usize) -> Vec<String> {
        let mut seen: Vec<String> = Vec::new();
        let mut set = std::collections::HashSet::new();
        for r in &self.rows {
            if let Some(l) = r.levels.get(i)
                && set.insert(l.as_str())
            {
                seen.push(l.clone());
            }
        }
        order_levels(seen)
    }

    /// The table restricted to `names` (in that order); the other factors are dropped, so rows
    /// that differed only in them become duplicates of one cell.
    pub fn select(&self, names: &[String]) -> Result<LongTable, Error> {
        let idx = names
            .iter()
            .map(|n| self.factor_index(n))
            .collect::<Result<Vec<_>, _>>()?;
        for (k, n) in names.iter().enumerate() {
            if names[..k].contains(n) {
                return Err(Error::invalid(
                    "within",
                    format!("{n:?}"),
                    "a factor is named twice",
                ));
            }
        }
        let rows = self
            .rows
            .iter()
            .map(|r| Row {
                subject: r.subject.clone(),
                levels: idx.iter().map(|&i| r.levels[i].clone()).collect(),
                value: r.value,
            })
            .collect();
        Ok(LongTable {
            factors: names.to_vec(),
            rows,
        })
    }

    /// Sorted distinct subjects.
    pub fn subjects(&self) -> Vec<String> {
        let mut s: Vec<String> = self.rows.iter().map(|r| r.subject.clone()).collect();
        s.sort();
        s.dedup();
        s
    }

    /// One value per (subject, level of factor `i`), applying the duplicate policy. Rows that
    /// differ in other factors count as duplicates: the error says so.
    pub fn by_subject_and_level(
        &self,
        i: usize,
        dups: Duplicates,
    ) -> Result<BTreeMap<(String, String), f64>, Error> {
        let mut acc: BTreeMap<(String, String), (f64, usize)> = BTreeMap::new();
        for r in &self.rows {
            let e = acc
                .entry((r.subject.clone(), r.levels[i].clone()))
                .or_insert((0.0, 0));
            e.0 += r.value;
            e.1 += 1;
        }
        let others: Vec<&String> = self
            .factors
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, f)| f)
            .collect();
        let mut out = BTreeMap::new();
        for ((s, l), (sum, n)) in acc {
            if n > 1 && dups == Duplicates::Refuse {
                let hint = if others.is_empty() {
                    String::new()
                } else {
                    format!(" (rows differing in {others:?} count as duplicates)")
                };
                return Err(Error::invalid(
                    "rows",
                    format!("subject {s:?} with {n} rows at {}={l}", self.factors[i]),
                    &format!(
                        "duplicated cell{hint}; aggregate first or opt in to averaging duplicates"
                    ),
                ));
            }
            out.insert((s, l), sum / n as f64);
        }
        Ok(out)
    }
}

/// Orders levels: numerically when all parse as finite numbers, else by bytes.
pub fn order_levels(mut levels: Vec<String>) -> Vec<String> {
    let nums: Option<Vec<f64>> = levels
        .iter()
        .map(|l| l.trim().parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect();
    match nums {
        Some(_) => levels.sort_by(|a, b| {
            let (x, y) = (
                a.trim().parse::<f64>().unwrap_or(0.0),
                b.trim().parse::<f64>().unwrap_or(0.0),
            );
            x.total_cmp(&y).then_with(|| a.cmp(b))
        }),
        None => levels.sort(),
    }
    levels
}

/// A complete, balanced within-subject design: exactly one value per subject and cell.
/// Cells are the Cartesian product of the factors' levels, the first factor varying slowest.
#[derive(Debug, Clone, PartialEq)]
pub struct WithinDesign {
    pub factors: Vec<String>,
    pub levels: Vec<Vec<String>>,
    /// Sorted subject ids.
    pub subjects: Vec<String>,
    /// Row-major subjects x cells: `values[s * cells + c]`.
    pub values: Vec<f64>,
}

/// Most cells of a within design (the covariance matrices are cells x cells).
pub const MAX_CELLS: usize = 512;

impl WithinDesign {
    /// Builds the design from a table whose factors are all within-subject factors.
    pub fn from_table(t: &LongTable, dups: Duplicates) -> Result<Self, Error> {
        if t.factors.is_empty() {
            return Err(Error::invalid(
                "within",
                "[]",
                "name at least one within-subject factor",
            ));
        }
        let levels: Vec<Vec<String>> = (0..t.factors.len()).map(|i| t.levels(i)).collect();
        for (f, l) in t.factors.iter().zip(&levels) {
            if l.len() < 2 {
                return Err(Error::invalid(
                    &format!("factor {f:?}"),
                    format!("{l:?}"),
                    "a factor needs at least 2 levels",
                ));
            }
        }
        let cells = levels
            .iter()
            .try_fold(1usize, |acc, l| acc.checked_mul(l.len()));
        let cells = match cells {
            Some(c) if c <= MAX_CELLS => c,
            _ => {
                return Err(Error::invalid(
                    "within",
                    format!("{:?}", t.factors),
                    &format!("at most {MAX_CELLS} cells (product of the numbers of levels)"),
                ));
            }
        };
        let subjects = t.subjects();
        if subjects.len() < 3 {
            return Err(Error::invalid(
                "subjects",
                subjects.len(),
                "a repeated-measures ANOVA needs at least 3 subjects",
            ));
        }
        let level_index: Vec<HashMap<&str, usize>> = levels
            .iter()
            .map(|l| l.iter().enumerate().map(|(i, s)| (s.as_str(), i)).collect())
            .collect();
        let subject_index: HashMap<&str, usize> = subjects
            .iter()
            .enumerate()
            .map(|(i, s)| (s.as_str(), i))
            .collect();
        let mut sum = vec![0.0; subjects.len() * cells];
        let mut count = vec![0usize; subjects.len() * cells];
        for r in &t.rows {
            let mut c = 0;
            for (k, l) in r.levels.iter().enumerate() {
                // Every level of every row is in its factor's index by construction.
                let li = level_index[k].get(l.as_str()).copied().unwrap_or(0);
                c = c * levels[k].len() + li;
            }
            let s = subject_index.get(r.subject.as_str()).copied().unwrap_or(0);
            sum[s * cells + c] += r.value;
            count[s * cells + c] += 1;
        }
        let describe = |c: usize| -> String {
            let mut rest = c;
            let mut parts = vec![String::new(); levels.len()];
            for k in (0..levels.len()).rev() {
                let n = levels[k].len();
                parts[k] = format!("{}={}", t.factors[k], levels[k][rest % n]);
                rest /= n;
            }
            parts.join(", ")
        };
        for (s, subject) in subjects.iter().enumerate() {
            for c in 0..cells {
                match count[s * cells + c] {
                    0 => {
                        return Err(Error::invalid(
                            "rows",
                            format!("subject {subject:?} has no value at {}", describe(c)),
                            "unbalanced within-subject design: every subject needs every cell (drop the subject or the level)",
                        ));
                    }
                    1 => {}
                    n if dups == Duplicates::Refuse => {
                        return Err(Error::invalid(
                            "rows",
                            format!("subject {subject:?} has {n} values at {}", describe(c)),
                            "duplicated cell; aggregate first or opt in to averaging duplicates",
                        ));
                    }
                    _ => {}
                }
            }
        }
        let values = sum.iter().zip(&count).map(|(s, &n)| s / n as f64).collect();
        Ok(WithinDesign {
            factors: t.factors.clone(),
            levels,
            subjects,
            values,
        })
    }

    pub fn cells(&self) -> usize {
        self.levels.iter().map(Vec::len).product()
    }
}

/// A parsed CSV file: a header and records of strings (RFC 4180: commas, double quotes with
/// `""` escapes, CRLF or LF line ends, an optional UTF-8 byte-order mark).
#[derive(Debug, Clone, PartialEq)]
pub struct Csv {
    pub header: Vec<String>,
    /// (line number in the file, from 1, where the record starts; fields).
    pub records: Vec<(usize, Vec<String>)>,
}

/// Parses CSV text; errors name the line.
pub fn parse_csv(text: &str) -> Result<Csv, Error> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut records: Vec<(usize, Vec<String>)> = Vec::new();
    let mut field = String::new();
    let mut fields: Vec<String> = Vec::new();
    let mut in_quotes = false;
    let mut line = 1usize;
    let mut start_line = 1usize;
    let mut chars = text.chars().peekable();
    let mut record_started = false;
    while let Some(ch) = chars.next() {
        if in_quotes {
            match ch {
                '"' if chars.peek() == Some(&'"') => {
                    chars.next();
                    field.push('"');
                }
                '"' => in_quotes = false,
                '\n' => {
                    line += 1;
                    field.push('\n');
                }
                c => field.push(c),
            }
            continue;
        }
        match ch {
            '"' if field.is_empty() => {
                in_quotes = true;
                record_started = true;
            }
            ',' => {
                fields.push(std::mem::take(&mut field));
                record_started = true;
            }
            '\r' if chars.peek() == Some(&'\n') => {}
            '\n' => {
                if record_started || !field.is_empty() {
                    fields.push(std::mem::take(&mut field));
                    records.push((start_line, std::mem::take(&mut fields)));
                }
                record_started = false;
                line += 1;
                start_line = line;
            }
            c => {
                field.push(c);
                record_started = true;
            }
        }
        if records.len() > MAX_ROWS + 1 {
            return Err(Error::invalid(
                "csv",
                format!("more than {MAX_ROWS} rows"),
                "file too large",
            ));
        }
    }
    if in_quotes {
        return Err(Error::invalid(
            &format!("csv line {start_line}"),
            "unterminated quote",
            "close the quoted field",
        ));
    }
    if record_started || !field.is_empty() {
        fields.push(field);
        records.push((start_line, fields));
    }
    let mut it = records.into_iter();
    let (_, header) = it
        .next()
        .ok_or_else(|| Error::invalid("csv", "empty file", "need a header row"))?;
    let header: Vec<String> = header.into_iter().map(|h| h.trim().to_string()).collect();
    let records: Vec<(usize, Vec<String>)> = it.collect();
    for (ln, r) in &records {
        if r.len() != header.len() {
            return Err(Error::invalid(
                &format!("csv line {ln}"),
                format!("{} fields", r.len()),
                &format!("the header has {} columns", header.len()),
            ));
        }
    }
    Ok(Csv { header, records })
}

impl Csv {
    /// Index of a column; an unknown name lists the header.
    pub fn column(&self, name: &str) -> Result<usize, Error> {
        self.header.iter().position(|h| h == name).ok_or_else(|| {
            Error::invalid(
                "column",
                format!("{name:?}"),
                &format!("unknown column; the file has {:?}", self.header),
            )
        })
    }

    /// The non-empty text of a cell (trimmed).
    fn text<'a>(&self, line: usize, rec: &'a [String], col: usize) -> Result<&'a str, Error> {
        let v = rec[col].trim();
        if v.is_empty() {
            return Err(Error::invalid(
                &format!("csv line {line}, column {:?}", self.header[col]),
                "\"\"",
                "empty value",
            ));
        }
        Ok(v)
    }

    /// A finite number in a cell; "NA", "NaN", "inf" and text are refused by line and column.
    fn number(&self, line: usize, rec: &[String], col: usize) -> Result<f64, Error> {
        let v = self.text(line, rec, col)?;
        match v.parse::<f64>() {
            Ok(x) if x.is_finite() => Ok(x),
            _ => Err(Error::invalid(
                &format!("csv line {line}, column {:?}", self.header[col]),
                format!("{v:?}"),
                "must be a finite number",
            )),
        }
    }

    /// A numeric column.
    pub fn numeric_column(&self, name: &str) -> Result<Vec<f64>, Error> {
        let c = self.column(name)?;
        self.records
            .iter()
            .map(|(ln, r)| self.number(*ln, r, c))
            .collect()
    }

    /// A long table of `subject`, `factors` and `value` columns.
    pub fn long_table(
        &self,
        subject: &str,
        factors: &[String],
        value: &str,
    ) -> Result<LongTable, Error> {
        let s = self.column(subject)?;
        let f = factors
            .iter()
            .map(|n| self.column(n))
            .collect::<Result<Vec<_>, _>>()?;
        let v = self.column(value)?;
        let mut rows = Vec::with_capacity(self.records.len());
        for (ln, r) in &self.records {
            rows.push(Row {
                subject: self.text(*ln, r, s)?.to_string(),
                levels: f
                    .iter()
                    .map(|&c| self.text(*ln, r, c).map(str::to_string))
                    .collect::<Result<_, _>>()?,
                value: self.number(*ln, r, v)?,
            });
        }
        LongTable::new(factors.to_vec(), rows)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(csv: &str, within: &[&str]) -> Result<LongTable, Error> {
        let w: Vec<String> = within.iter().map(|s| s.to_string()).collect();
        parse_csv(csv)?.long_table("subject", &w, "value")
    }

    #[test]
    fn parses_quotes_crlf_and_bom() {
        let c = parse_csv("\u{feff}a,\"b, c\"\r\n1,\"x \"\"q\"\"\"\r\n\r\n2,y\n").unwrap();
        assert_eq!(c.header, vec!["a", "b, c"]);
        assert_eq!(
            c.records,
            vec![
                (2, vec!["1".into(), "x \"q\"".into()]),
                (4, vec!["2".into(), "y".into()])
            ]
        );
    }

    #[test]
    fn errors_name_line_and_column() {
        let e = table("subject,r,value\ns1,1,2\ns1,2,NA\n", &["r"]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "csv line 3, column \"value\" = \"NA\": must be a finite number"
        );
        let e = table("subject,r,value\ns1,1,\n", &["r"]).unwrap_err();
        assert!(e.to_string().contains("line 2, column \"value\""), "{e}");
        let e = table("subject,r,value\ns1,1,NaN\n", &["r"]).unwrap_err();
        assert!(e.to_string().contains("finite"), "{e}");
        let e = table("subject,r,value\ns1,1,2\n", &["arm"]).unwrap_err();
        assert!(e.to_string().contains("\"arm\": unknown column"), "{e}");
        let e = parse_csv("a,b\n1\n").unwrap_err();
        assert!(e.to_string().contains("csv line 2"), "{e}");
    }

    #[test]
    fn numeric_levels_sort_numerically() {
        let l = order_levels(vec!["10".into(), "2.5".into(), "0.5".into(), "1".into()]);
        assert_eq!(l, vec!["0.5", "1", "2.5", "10"]);
        let l = order_levels(vec!["paretic".into(), "nonparetic".into(), "B".into()]);
        assert_eq!(l, vec!["B", "nonparetic", "paretic"]);
    }

    #[test]
    fn design_refuses_missing_and_duplicate_cells() {
        let base = "subject,r,value\ns1,a,1\ns1,b,2\ns2,a,3\ns2,b,4\ns3,a,5\n";
        let e = WithinDesign::from_table(&table(base, &["r"]).unwrap(), Duplicates::Refuse)
            .unwrap_err();
        assert!(
            e.to_string().contains("subject \"s3\" has no value at r=b"),
            "{e}"
        );
        let dup = format!("{base}s3,b,6\ns3,b,8\n");
        let t = table(&dup, &["r"]).unwrap();
        let e = WithinDesign::from_table(&t, Duplicates::Refuse).unwrap_err();
        assert!(
            e.to_string().contains("subject \"s3\" has 2 values at r=b"),
            "{e}"
        );
        let d = WithinDesign::from_table(&t, Duplicates::Mean).unwrap();
        assert_eq!(d.values, vec![1.0, 2.0, 3.0, 4.0, 5.0, 7.0]);
        let one = "subject,r,value\ns1,a,1\ns2,a,3\ns3,a,5\n";
        let e =
            WithinDesign::from_table(&table(one, &["r"]).unwrap(), Duplicates::Refuse).unwrap_err();
        assert!(e.to_string().contains("at least 2 levels"), "{e}");
        let two = "subject,r,value\ns1,a,1\ns1,b,3\ns2,a,5\ns2,b,1\n";
        let e =
            WithinDesign::from_table(&table(two, &["r"]).unwrap(), Duplicates::Refuse).unwrap_err();
        assert!(e.to_string().contains("at least 3 subjects"), "{e}");
    }

    #[test]
    fn cells_are_first_factor_slowest() {
        let csv = "subject,a,b,value\n\
                   s1,x,p,1\ns1,x,q,2\ns1,y,p,3\ns1,y,q,4\n\
                   s2,y,q,8\ns2,y,p,7\ns2,x,q,6\ns2,x,p,5\n\
                   s3,x,p,9\ns3,x,q,10\ns3,y,p,11\ns3,y,q,12\n";
        let d = WithinDesign::from_table(&table(csv, &["a", "b"]).unwrap(), Duplicates::Refuse)
            .unwrap();
        assert_eq!(d.values, (1..=12).map(f64::from).collect::<Vec<_>>());
        assert_eq!(d.subjects, vec!["s1", "s2", "s3"]);
    }
}
