//! Small checks shared by every service's request validation.

use crate::Error;

/// An id chosen by a client: 1-64 characters of `[A-Za-z0-9._-]`.
pub fn client_id(field: &str, value: &str) -> Result<(), Error> {
    let ok = !value.is_empty()
        && value.len() <= 64
        && value
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-'));
    if ok {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            format!("{value:?}"),
            "must be 1-64 characters of [A-Za-z0-9._-]",
        ))
    }
}

/// A finite number.
pub fn finite(field: &str, value: f64) -> Result<f64, Error> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(Error::invalid(field, value, "must be finite"))
    }
}

/// Every value finite; names the first bad index.
pub fn all_finite(field: &str, values: &[f64]) -> Result<(), Error> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::invalid(
            &format!("{field}[{i}]"),
            values[i],
            "samples must be finite",
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids() {
        assert!(client_id("id", "P-001_a.b").is_ok());
        assert!(client_id("id", "").is_err());
        assert!(client_id("id", "has space").is_err());
        assert!(client_id("id", &"x".repeat(65)).is_err());
    }

    #[test]
    fn finiteness_names_index() {
        let e = all_finite("fx", &[1.0, f64::NAN]).unwrap_err();
        assert!(e.to_string().starts_with("fx[1] = NaN"), "{e}");
    }
}
