//! Writing a joint log: [`write_header`], [`write_row`], and [`RoundTrip`], the full-precision
//! number format of every CSV the crate writes.

use super::Sample;
use std::fmt;
use std::io::Write;

/// An `f64` displayed at full round-trip precision: the shortest decimal that parses back to the
/// same bits. Plain notation for ordinary magnitudes (`1e-5 ≤ |x| < 1e16`, written as Rust's `{}`
/// writes them), exponent notation for the very small and very large (as Rust's `{:e}`: Rust's
/// `{}` never uses an exponent, so 1e-300 would take 300 digits).
///
/// The digits come from the `zmij` crate (Zverovich's Żmij, after Giulietti's Schubfach):
/// the same shortest, closest digits as std's Grisu/Dragon, in under half the instructions of
/// the `ryu` crate used before (callgrind: 158 against 348 per value, over the values of an
/// `estimate` output). It switches to exponent notation at the same magnitudes as this format;
/// its `+` in a positive exponent (`1e+16`) and its `.0` after an integral value (`3.0`,
/// `-0.0`) are dropped, and the rare values where std could break a tie otherwise are written
/// by std (`may_tie`). The tests of this module compare the text with std's on edges and
/// random bits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoundTrip(pub f64);

impl RoundTrip {
    /// zmij's text as two pieces to write one after the other (the second empty but for a
    /// positive exponent, whose `+` falls between them), its `.0` dropped; or `None` where
    /// std's must be written instead: non-finite values and possible ties ([`may_tie`]).
    #[inline]
    fn fast(self, buf: &mut zmij::Buffer) -> Option<(&str, &str)> {
        if !self.0.is_finite() || may_tie(self.0) {
            return None;
        }
        let s = buf.format_finite(self.0);
        if self.0.abs() >= 1e16 {
            if let Some((digits, exp)) = s.split_once("e+") {
                return Some((&s[..digits.len() + 1], exp));
            }
        }
        Some((s.strip_suffix(".0").unwrap_or(s), ""))
    }

    /// Appends the text to `out` (the hot path of the CSV writers: no formatter machinery).
    #[inline]
    pub fn push_to(self, out: &mut String) {
        match self.fast(&mut zmij::Buffer::new()) {
            Some((a, b)) => {
                out.push_str(a);
                if !b.is_empty() {
                    out.push_str(b);
                }
            }
            None => {
                let _ = std::fmt::Write::write_fmt(out, format_args!("{}", StdText(self.0)));
            }
        }
    }

    /// Writes the text to `w`, without the formatter machinery where it can.
    #[inline]
    fn write_to<W: Write>(self, w: &mut W) -> std::io::Result<()> {
        match self.fast(&mut zmij::Buffer::new()) {
            Some((a, b)) => {
                w.write_all(a.as_bytes())?;
                w.write_all(b.as_bytes())
            }
            None => write!(w, "{}", StdText(self.0)),
        }
    }
}

impl fmt::Display for RoundTrip {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.fast(&mut zmij::Buffer::new()) {
            Some((a, b)) => {
                f.write_str(a)?;
                f.write_str(b)
            }
            None => StdText(self.0).fmt(f),
        }
    }
}

/// The format with std's formatter alone: `{}` for `1e-5 ≤ |x| < 1e16`, zero and non-finite
/// values, `{:e}` elsewhere.
struct StdText(f64);

impl fmt::Display for StdText {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let a = self.0.abs();
        if a == 0.0 || !a.is_finite() || (1e-5..1e16).contains(&a) {
            write!(f, "{}", self.0)
        } else {
            write!(f, "{:e}", self.0)
        }
    }
}

/// Whether `x` may lie exactly halfway between two shortest decimals, where std may break the
/// tie otherwise than the fast path (ryu wrote `-585685624334370.2`, std `…370.3` for
/// `…370.25`). A tie needs
/// the exact decimal value of `x` to have at most 18 significant digits (the shortest's ≤ 17
/// and a final 5). With `x = m·2^e`, `m` odd: for `e < 0` the exact value is `m·5^(−e)` digits
/// (so `−e ≤ 25`), for `e ≥ 0` an integer, only ambiguous from `2^53` on (below it every
/// integer is exact and the shortest text is the integer). Such values (short binary
/// fractions like 1.5, integers past 2^53) are rare in logs and take std's path.
#[inline]
fn may_tie(x: f64) -> bool {
    let bits = x.to_bits();
    let biased = ((bits >> 52) & 0x7ff) as i32;
    let frac = bits & ((1u64 << 52) - 1);
    let (m, e) = if biased == 0 {
        (frac, -1074)
    } else {
        (frac | (1u64 << 52), biased - 1075)
    };
    if m == 0 {
        return false;
    }
    let tz = m.trailing_zeros();
    let (m, e) = (m >> tz, e + tz as i32);
    if e >= 0 {
        return x.abs() >= 9007199254740992.0; // 2^53
    }
    let k = (-e) as u32;
    k <= 25 && (m as u128) * 5u128.pow(k) < 1_000_000_000_000_000_000
}

/// One CSV record, `fields` through the csv crate's quoting (a name with a comma, quote or line
/// end becomes one quoted field, as every CSV reader reads it back), with its `\n`. Every CSV
/// header the crate writes goes through here, so a joint or link name cannot widen a header
/// beyond its rows.
pub fn csv_record<S: AsRef<[u8]>>(fields: &[S]) -> String {
    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    // Writing into a Vec cannot fail; the fallback only keeps this infallible.
    let ok = w.write_record(fields).is_ok();
    match w.into_inner() {
        Ok(bytes) if ok => String::from_utf8_lossy(&bytes).into_owned(),
        _ => String::from("\n"),
    }
}

/// One CSV field as [`csv_record`] quotes it, without a line end: for a name written inside a
/// row built number by number (quote it once, before the loop).
pub fn csv_field(name: &str) -> String {
    if name.is_empty() {
        return String::new();
    }
    let mut record = csv_record(&[name]);
    record.pop();
    record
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
    let groups: &[&str] = if with_dq {
        &["q.", "dq.", "tau."]
    } else {
        &["q.", "tau."]
    };
    let mut fields = vec![String::from("t")];
    for prefix in groups {
        fields.extend(joints.iter().map(|j| format!("{prefix}{}", j.as_ref())));
    }
    w.write_all(csv_record(&fields).as_bytes())
}

/// Writes one row in the order of [`write_header`]: `t`, q, dq (when `sample.has_dq`; the header
/// must have been written `with_dq` alike), τ, each at full round-trip precision ([`RoundTrip`]).
/// Allocates nothing (given a buffered writer).
///
/// # Errors
/// Whatever `w` returns.
pub fn write_row<W: Write>(w: &mut W, sample: &Sample) -> std::io::Result<()> {
    RoundTrip(sample.t).write_to(w)?;
    let dq: &[f64] = if sample.has_dq {
        sample.dq.as_slice()
    } else {
        &[]
    };
    for v in sample.q.iter().chain(dq).chain(sample.tau.iter()) {
        w.write_all(b",")?;
        RoundTrip(*v).write_to(w)?;
    }
    w.write_all(b"\n")
}

#[cfg(test)]
mod tests {
    use super::RoundTrip;
    use rand::{Rng, SeedableRng};

    /// The format as it was written before `ryu` and `zmij`, with std's formatter alone: the
    /// reference.
    fn std_form(x: f64) -> String {
        let a = x.abs();
        if a == 0.0 || !a.is_finite() || (1e-5..1e16).contains(&a) {
            format!("{x}")
        } else {
            format!("{x:e}")
        }
    }

    fn check(x: f64) {
        let ours = RoundTrip(x).to_string();
        assert_eq!(ours, std_form(x), "bits {:#018x}", x.to_bits());
        let mut pushed = String::from("a,");
        RoundTrip(x).push_to(&mut pushed);
        assert_eq!(&pushed[2..], ours);
        let mut written = Vec::new();
        RoundTrip(x).write_to(&mut written).unwrap();
        assert_eq!(written, ours.as_bytes());
        if x.is_finite() {
            assert_eq!(ours.parse::<f64>().unwrap().to_bits(), x.to_bits());
        }
    }

    /// Byte for byte std's text: on the special values, both sides of the two notation
    /// switches, integers, subnormals, random bit patterns (every magnitude) and random values
    /// of every decimal magnitude that the logs hold.
    #[test]
    fn same_text_as_std_on_random_bits_and_edges() {
        let mut edges = vec![
            0.0,
            -0.0,
            f64::NAN,
            -f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MAX,
            f64::MIN,
            f64::MIN_POSITIVE,
            f64::EPSILON,
            f64::from_bits(1),
            f64::from_bits(0x000f_ffff_ffff_ffff),
            1.0,
            -1.0,
            0.1,
            0.3,
            1e15,
            123456789012345.0,
            9007199254740993.0,
            -2.5e-7,
            1e-300,
            0.25,
            // a tie: ryu wrote …370.2, std …370.3
            f64::from_bits(0xc300a56c7cb54112),
            0.5,
            1.5,
            -2.5,
            2.5e15,
            9007199254740992.0,
            18014398509481990.0,
        ];
        for b in [1e-5f64, 1e16, 1e-4, 1e15, 1e-6, 1e17] {
            for x in [b, b.next_down(), b.next_up()] {
                edges.push(x);
                edges.push(-x);
            }
        }
        for i in -20..=20 {
            edges.push(i as f64 * 1e3);
        }
        for x in edges {
            check(x);
        }
        let mut rng = rand::rngs::StdRng::seed_from_u64(17);
        for _ in 0..200_000 {
            check(f64::from_bits(rng.random::<u64>()));
        }
        for _ in 0..200_000 {
            let e: i32 = rng.random_range(-8..=18);
            let x = rng.random_range(-1.0..1.0) * 10f64.powi(e);
            check(x);
            // values with few digits (integers, short decimals) take other branches
            check((x * 1e3).round() / 1e3);
            check(x.round());
        }
    }
}
