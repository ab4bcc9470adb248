//! Warnings on an `identify` fit that its numbers alone do not show: an ill-conditioned fit
//! (parameter combinations the motion barely excites, whose values are noise), and a contact inside
//! the window (a stretch whose residual stands far above its level).

use crate::observer::identify::Fit;

/// Above this condition number of the scaled normal matrix (the square of the regressor's),
/// some fitted combinations are excited 1e4 times less than the best one: their values are
/// dominated by noise and model error.
pub(super) const ILL_CONDITIONED: f64 = 1e8;

/// What to do about an ill-conditioned fit, or `None` when it is fine.
pub(super) fn conditioning_advice(fit: &Fit) -> Option<String> {
    if fit.condition.is_finite() && fit.condition <= ILL_CONDITIONED {
        return None;
    }
    let what = if fit.condition.is_finite() {
        format!("{:.1e}, above {ILL_CONDITIONED:.0e}", fit.condition)
    } else {
        "infinite".to_string()
    };
    if fit.physical {
        // `--physical` fits every body's ten parameters (`base` becomes `inertial`: a base
        // combination alone has no physical meaning), so the unexcited combinations are there
        // by construction; advising `--params base` would repeat what the user asked for
        return Some(format!(
            "the fit is ill-conditioned (condition number {what}): with --physical every fitted body's 10 inertial parameters are fitted, and the combinations this window's motion does not excite are held by the physical constraint and --regularization (toward the URDF's values), not by the data; the identifiable combinations are what `--params base` without --physical fits, and a richer motion (`sensorless excite`) excites more of them"
        ));
    }
    Some(format!(
        "the fit is ill-conditioned (condition number {what}): some parameter combinations are barely excited by this window's motion and their fitted values are unreliable; fit `--params base` (only the identifiable combinations), use a longer or richer motion (`sensorless excite`), or raise --regularization to hold them near the URDF's values"
    ))
}

/// The warning for stretches of the window whose residual stands far above its level
/// ([`crate::observer::identify::ContactSuspect`]): a contact biases every fitted parameter.
pub(super) fn contact_warning(fit: &Fit, joints: &[String]) -> Option<String> {
    let s = &fit.contact_suspects;
    let first = s.first()?;
    let list: Vec<String> = s
        .iter()
        .take(3)
        .map(|c| {
            format!(
                "t = {}..{} s ({} {} N m, {:.0}x its level)",
                super::eval::sig(c.window[0]),
                super::eval::sig(c.window[1]),
                joints.get(c.joint).map_or("?", String::as_str),
                super::eval::sig(c.rms_nm),
                c.ratio
            )
        })
        .collect();
    let more = if s.len() > 3 {
        format!(" and {} more", s.len() - 3)
    } else {
        String::new()
    };
    Some(format!(
        "the residual stands far above its level in {}{more}: a contact or collision in the \
         window? It biases every fitted parameter; fit a contact-free window with --from/--until \
         (e.g. --until {})",
        list.join(", "),
        super::eval::sig(first.window[0])
    ))
}
