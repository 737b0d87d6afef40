//! The stored form of a [`Model`]: a small versioned little-endian binary layout, so a model
//! reloads bit for bit (every f64 as its 8 bytes; no decimal round trip) and re-encodes to
//! the same bytes.
//!
//! Layout (version 1): magic `DYADGAIT`, u32 version, u32 channel count and each name
//! (u32 length + UTF-8), f64 rate, u8 basis flags (1 quadratic, 2 cubic, 4 trig), scaler
//! means and scales (u32 length + f64s each), SVM means and inverse scales, u32 classes and
//! each weight row, u64 min dwell, u32 mode count, u32 N and each N×N operator column-major.

use dyad_kit::Error;
use nalgebra::DMatrix;

use crate::basis::{Basis, Scaler};
use crate::ncd::Model;
use crate::svm::LinearSvm;

const MAGIC: &[u8; 8] = b"DYADGAIT";
/// The layout version written.
pub const VERSION: u32 = 1;
/// Largest count a length field may claim (guards allocation on corrupt input).
const MAX_LEN: usize = 1 << 24;

/// Encodes a model.
pub fn encode(m: &Model) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(MAGIC);
    put_u32(&mut out, VERSION);
    put_u32(&mut out, m.channel_names.len() as u32);
    for n in &m.channel_names {
        put_u32(&mut out, n.len() as u32);
        out.extend_from_slice(n.as_bytes());
    }
    out.extend_from_slice(&m.rate_hz.to_le_bytes());
    let flags = u8::from(m.basis.quadratic)
        | (u8::from(m.basis.cubic) << 1)
        | (u8::from(m.basis.trig) << 2);
    out.push(flags);
    put_f64s(&mut out, &m.scaler.mean);
    put_f64s(&mut out, &m.scaler.scale);
    put_f64s(&mut out, &m.svm.mean);
    put_f64s(&mut out, &m.svm.inv_scale);
    put_u32(&mut out, m.svm.weights.len() as u32);
    for w in &m.svm.weights {
        put_f64s(&mut out, w);
    }
    out.extend_from_slice(&(m.min_dwell as u64).to_le_bytes());
    put_u32(&mut out, m.mode_operators.len() as u32);
    let n = m.mode_operators.first().map_or(0, |k| k.nrows());
    put_u32(&mut out, n as u32);
    for k in &m.mode_operators {
        for v in k.iter() {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

fn put_u32(out: &mut Vec<u8>, v: u32) {
    out.extend_from_slice(&v.to_le_bytes());
}

fn put_f64s(out: &mut Vec<u8>, v: &[f64]) {
    put_u32(out, v.len() as u32);
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

fn corrupt(what: &str) -> Error {
    Error::InvalidArgument(format!("model bytes: {what}"))
}

impl Reader<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], Error> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.b.len())
            .ok_or_else(|| corrupt("truncated"))?;
        let s = &self.b[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u32(&mut self) -> Result<u32, Error> {
        let s = self.take(4)?;
        Ok(u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
    }
    fn len(&mut self) -> Result<usize, Error> {
        let n = self.u32()? as usize;
        if n > MAX_LEN {
            return Err(corrupt("length field too large"));
        }
        Ok(n)
    }
    fn u64(&mut self) -> Result<u64, Error> {
        let s = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(s);
        Ok(u64::from_le_bytes(a))
    }
    fn f64(&mut self) -> Result<f64, Error> {
        Ok(f64::from_bits(self.u64()?))
    }
    fn f64s(&mut self) -> Result<Vec<f64>, Error> {
        let n = self.len()?;
        (0..n).map(|_| self.f64()).collect()
    }
}

/// Decodes a model, refusing truncated, inconsistent or foreign bytes.
pub fn decode(bytes: &[u8]) -> Result<Model, Error> {
    let mut r = Reader { b: bytes, at: 0 };
    if r.take(8)? != MAGIC {
        return Err(corrupt("not a gait model (bad magic)"));
    }
    let version = r.u32()?;
    if version != VERSION {
        return Err(corrupt(&format!(
            "layout version {version}, this build reads {VERSION}"
        )));
    }
    let channels = r.len()?;
    let mut channel_names = Vec::with_capacity(channels.min(1024));
    for _ in 0..channels {
        let n = r.len()?;
        let s =
            std::str::from_utf8(r.take(n)?).map_err(|_| corrupt("channel name is not UTF-8"))?;
        channel_names.push(s.to_string());
    }
    let rate_hz = r.f64()?;
    let flags = r.take(1)?[0];
    if flags > 7 {
        return Err(corrupt("unknown basis flags"));
    }
    let basis = Basis {
        quadratic: flags & 1 != 0,
        cubic: flags & 2 != 0,
        trig: flags & 4 != 0,
    };
    let scaler = Scaler {
        mean: r.f64s()?,
        scale: r.f64s()?,
    };
    let svm_mean = r.f64s()?;
    let inv_scale = r.f64s()?;
    let classes = r.len()?;
    let weights = (0..classes)
        .map(|_| r.f64s())
        .collect::<Result<Vec<_>, _>>()?;
    let min_dwell = r.u64()? as usize;
    let modes = r.len()?;
    let n = r.len()?;
    let mut mode_operators = Vec::with_capacity(modes.min(1024));
    for _ in 0..modes {
        let vals = (0..n * n).map(|_| r.f64()).collect::<Result<Vec<_>, _>>()?;
        mode_operators.push(DMatrix::from_vec(n, n, vals));
    }
    if r.at != bytes.len() {
        return Err(corrupt("trailing bytes"));
    }
    let nb = basis.len(channels);
    let ok = scaler.mean.len() == channels
        && scaler.scale.len() == channels
        && svm_mean.len() == nb - 1
        && inv_scale.len() == nb - 1
        && classes >= 1
        && weights.iter().all(|w| w.len() == nb)
        && min_dwell >= 1
        && (modes == 0 || n == nb);
    if !ok {
        return Err(corrupt(
            "sizes do not agree with the channel count and basis",
        ));
    }
    Ok(Model {
        channel_names,
        rate_hz,
        basis,
        scaler,
        svm: LinearSvm {
            mean: svm_mean,
            inv_scale,
            weights,
        },
        min_dwell,
        mode_operators,
    })
}
