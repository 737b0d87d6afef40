//! Demonstrations as text: CSV (a header `t,<dimension names>` then one row per sample) and
//! JSON (`{"t": [..], "values": [[..], ..]}`), both ways.

use dyad_kit::{Error, Result};

use crate::coefficients::Trajectory;

/// Parses CSV. With `names`, the header must hold `t` and exactly those columns (any order);
/// without, every column but `t` is a dimension, in file order. Returns the trajectory and
/// the dimension names it read.
pub fn from_csv(text: &str, names: Option<&[String]>) -> Result<(Trajectory, Vec<String>)> {
    let mut lines = text.lines().map(str::trim).filter(|l| !l.is_empty());
    let header: Vec<String> = lines
        .next()
        .ok_or_else(|| Error::invalid("csv", "empty", "need a header row"))?
        .split(',')
        .map(|h| h.trim().to_string())
        .collect();
    let t_col = header
        .iter()
        .position(|h| h == "t")
        .ok_or_else(|| Error::invalid("csv header", header.join(","), "needs a t column"))?;
    let (dims, cols): (Vec<String>, Vec<usize>) = match names {
        Some(names) => {
            if header.len() != names.len() + 1 {
                return Err(Error::invalid(
                    "csv header",
                    header.join(","),
                    &format!(
                        "need t and the {} dimensions {}",
                        names.len(),
                        names.join(",")
                    ),
                ));
            }
            let mut cols = Vec::with_capacity(names.len());
            for n in names {
                let c = header.iter().position(|h| h == n).ok_or_else(|| {
                    Error::invalid(
                        "csv header",
                        header.join(","),
                        &format!("has no column {n}"),
                    )
                })?;
                cols.push(c);
            }
            (names.to_vec(), cols)
        }
        None => header
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != t_col)
            .map(|(i, h)| (h.clone(), i))
            .unzip(),
    };
    if dims.is_empty() {
        return Err(Error::invalid(
            "csv header",
            header.join(","),
            "needs a dimension column",
        ));
    }
    let mut times = Vec::new();
    let mut states = Vec::new();
    for (row, line) in lines.enumerate() {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != header.len() {
            return Err(Error::invalid(
                &format!("csv row {}", row + 1),
                fields.len(),
                &format!("need {} fields", header.len()),
            ));
        }
        let num = |c: usize| -> Result<f64> {
            fields[c].parse::<f64>().map_err(|_| {
                Error::invalid(
                    &format!("csv row {} column {}", row + 1, header[c]),
                    format!("{:?}", fields[c]),
                    "not a number",
                )
            })
        };
        times.push(num(t_col)?);
        for &c in &cols {
            states.push(num(c)?);
        }
    }
    Ok((Trajectory::new(dims.len(), times, states)?, dims))
}

/// Writes CSV with a header `t,<names>`. Values print with Rust's shortest round-trip
/// formatting, so parsing gives back the same bits.
pub fn to_csv(traj: &Trajectory, names: &[String]) -> String {
    let mut out = String::with_capacity(traj.len() * (traj.dims + 1) * 12);
    out.push('t');
    for n in names {
        out.push(',');
        out.push_str(n);
    }
    out.push('\n');
    for j in 0..traj.len() {
        out.push_str(&format!("{}", traj.times[j]));
        for v in traj.state(j) {
            out.push_str(&format!(",{v}"));
        }
        out.push('\n');
    }
    out
}

#[derive(serde::Serialize, serde::Deserialize)]
struct JsonTraj {
    t: Vec<f64>,
    values: Vec<Vec<f64>>,
}

/// Parses JSON `{"t": [..], "values": [[..], ..]}`; every row needs `dims` values.
pub fn from_json(text: &str, dims: usize) -> Result<Trajectory> {
    let j: JsonTraj = serde_json::from_str(text)
        .map_err(|e| Error::invalid("json", e, "need {\"t\": [..], \"values\": [[..], ..]}"))?;
    if let Some(i) = j.values.iter().position(|r| r.len() != dims) {
        return Err(Error::invalid(
            &format!("json values[{i}]"),
            j.values[i].len(),
            &format!("need {dims} values per sample"),
        ));
    }
    if j.values.len() != j.t.len() {
        return Err(Error::invalid(
            "json values",
            j.values.len(),
            &format!("need one row per time ({})", j.t.len()),
        ));
    }
    Trajectory::new(dims, j.t, j.values.concat())
}

/// Writes JSON (serde_json prints floats in round-trip form).
pub fn to_json(traj: &Trajectory) -> String {
    let j = JsonTraj {
        t: traj.times.clone(),
        values: (0..traj.len()).map(|i| traj.state(i).to_vec()).collect(),
    };
    serde_json::to_string(&j).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Trajectory {
        Trajectory::new(
            2,
            vec![0.0, 0.1, 0.30000000000000004],
            vec![1.0 / 3.0, -2.5e-17, 0.7, std::f64::consts::PI, -1.0, 1e300],
        )
        .unwrap()
    }

    #[test]
    fn csv_round_trips_bit_for_bit() {
        let names = vec!["theta".to_string(), "theta_dot".to_string()];
        let text = to_csv(&sample(), &names);
        let (back, got) = from_csv(&text, Some(&names)).unwrap();
        assert_eq!(back, sample());
        assert_eq!(got, names);
        // Columns may come in another order when the names are given.
        let swapped = "theta_dot,t,theta\n2,0,1\n3,1,4\n";
        let (t, _) = from_csv(swapped, Some(&names)).unwrap();
        assert_eq!(t.states, vec![1.0, 2.0, 4.0, 3.0]);
    }

    #[test]
    fn json_round_trips_bit_for_bit() {
        let back = from_json(&to_json(&sample()), 2).unwrap();
        assert_eq!(back, sample());
    }

    #[test]
    fn bad_text_is_refused_with_its_place() {
        let e = from_csv("x,y\n1,2\n", None).unwrap_err();
        assert!(e.to_string().contains("needs a t column"), "{e}");
        let e = from_csv("t,x\n0,1\n1,abc\n", None).unwrap_err();
        assert_eq!(e.to_string(), "csv row 2 column x = \"abc\": not a number");
        let e = from_csv("t,x\n0,1\n0,2\n", None).unwrap_err();
        assert!(e.to_string().contains("strictly increase"), "{e}");
        let e = from_json("{\"t\": [0, 1], \"values\": [[1, 2], [3]]}", 2).unwrap_err();
        assert!(e.to_string().starts_with("json values[1] = 1"), "{e}");
    }
}
