//! Writing a joint log: [`write_header`], [`write_row`], and [`RoundTrip`], the full-precision
//! number format of every CSV the crate writes.

use super::Sample;
use std::fmt;
use std::io::Write;

/// An `f64` displayed at full round-trip precision: the shortest decimal that parses back to the
/// same bits. Plain notation for ordinary magnitudes, exponent notation for the very small and
/// very large (Rust's `{}` never uses an exponent, so 1e-300 would take 300 digits).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoundTrip(pub f64);

impl fmt::Display for RoundTrip {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let a = self.0.abs();
        if a == 0.0 || !a.is_finite() || (1e-5..1e16).contains(&a) {
            write!(f, "{}", self.0)
        } else {
            write!(f, "{:e}", self.0)
        }
    }
}

/// Writes a CSV field, quoted where the name would otherwise break the row.
fn write_name<W: Write>(w: &mut W, name: &str) -> std::io::Result<()> {
    if name.contains([',', '"', '\n', '\r']) {
        write!(w, "\"{}\"", name.replace('"', "\"\""))
    } else {
        w.write_all(name.as_bytes())
    }
}

/// Writes the joint-log header for `joints`: `t`, `q.<joint>`…, `dq.<joint>`… (when `with_dq`),
/// `tau.<joint>`…, and a newline.
///
/// # Errors
/// Whatever `w` returns.
pub fn write_header<W: Write, S: AsRef<str>>(
    w: &mut W,
    joints: &[S],
    with_dq: bool,
) -> std::io::Result<()> {
    w.write_all(b"t")?;
    let groups: &[&str] = if with_dq {
        &["q.", "dq.", "tau."]
    } else {
        &["q.", "tau."]
    };
    for prefix in groups {
        for j in joints {
            w.write_all(b",")?;
            write_name(w, &format!("{prefix}{}", j.as_ref()))?;
        }
    }
    w.write_all(b"\n")
}

/// Writes one row in the order of [`write_header`]: `t`, q, dq (when `sample.has_dq`; the header
/// must have been written `with_dq` alike), τ, each at full round-trip precision ([`RoundTrip`]).
/// Allocates nothing (given a buffered writer).
///
/// # Errors
/// Whatever `w` returns.
pub fn write_row<W: Write>(w: &mut W, sample: &Sample) -> std::io::Result<()> {
    write!(w, "{}", RoundTrip(sample.t))?;
    let dq: &[f64] = if sample.has_dq {
        sample.dq.as_slice()
    } else {
        &[]
    };
    for v in sample.q.iter().chain(dq).chain(sample.tau.iter()) {
        write!(w, ",{}", RoundTrip(*v))?;
    }
    w.write_all(b"\n")
}
