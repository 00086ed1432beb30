//! One-dimensional root and minimum finding along a ray inside one cell (SPEC §4).

/// Golden ratio conjugate (√5 − 1)/2.
const INV_PHI: f64 = 0.618_033_988_749_894_8;

/// Newton–Raphson for a root of `f` in `[a, b]` where `f(a) > 0 ≥ f(b)`, safeguarded by bisection
/// so an iterate never leaves the bracket. `f` returns (value, derivative). `guess` (e.g. the
/// neighbouring ray's hit) is the first iterate when it lies inside the bracket. Returns the
/// root and the number of evaluations.
pub fn newton_bracketed(
    mut f: impl FnMut(f64) -> (f64, f64),
    mut a: f64,
    mut b: f64,
    fa: f64,
    fb: f64,
    guess: Option<f64>,
    tol: f64,
) -> (f64, u32) {
    debug_assert!(fa > 0.0 && fb <= 0.0);
    let mut x = match guess {
        Some(g) if g > a && g < b => g,
        _ => {
            let s = a + (b - a) * fa / (fa - fb);
            if s > a && s < b {
                s
            } else {
                0.5 * (a + b)
            }
        }
    };
    let mut evals = 0;
    for _ in 0..64 {
        let (v, d) = f(x);
        evals += 1;
        if v == 0.0 {
            return (x, evals);
        }
        if v > 0.0 {
            a = x;
        } else {
            b = x;
        }
        if b - a <= tol {
            return (if v > 0.0 { b } else { x }, evals);
        }
        let newton = x - v / d;
        let next = if d != 0.0 && newton > a && newton < b {
            newton
        } else {
            0.5 * (a + b)
        };
        if (next - x).abs() <= 0.25 * tol {
            return (next, evals);
        }
        x = next;
    }
    (0.5 * (a + b), evals)
}

/// Result of a minimum search that stops as soon as it sees a non-positive value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MinSearch {
    /// A sample at this parameter with this value ≤ 0: a root lies between the start and it.
    Crossed { t: f64, value: f64 },
    /// The minimum stayed positive: (parameter, value).
    Positive { t: f64, value: f64 },
}

/// Golden-section search for the minimum of `f` on `[a, b]`, to tolerance `tol`; stops early
/// when a sample is ≤ 0. Returns the outcome and the number of evaluations.
pub fn golden_section_min(
    mut f: impl FnMut(f64) -> f64,
    mut a: f64,
    mut b: f64,
    tol: f64,
) -> (MinSearch, u32) {
    let mut c = b - INV_PHI * (b - a);
    let mut d = a + INV_PHI * (b - a);
    let (mut fc, mut fd) = (f(c), f(d));
    let mut evals = 2;
    for _ in 0..80 {
        if fc <= 0.0 {
            return (MinSearch::Crossed { t: c, value: fc }, evals);
        }
        if fd <= 0.0 && fc > 0.0 {
            return (MinSearch::Crossed { t: d, value: fd }, evals);
        }
        if b - a <= tol {
            break;
        }
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - INV_PHI * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + INV_PHI * (b - a);
            fd = f(d);
        }
        evals += 1;
    }
    let (t, value) = if fc < fd { (c, fc) } else { (d, fd) };
    (MinSearch::Positive { t, value }, evals)
}

/// The case analysis of SPEC §4 on one candidate cell `[t_in, t_out]` of a ray. `phi` is the
/// interpolant along the ray times the sign of the side the ray starts on (so the surface is
/// where it falls to ≤ 0), `phi_d` its value and derivative in t; `f_in`, `d_in` are `phi_d(t_in)`.
/// Returns the root (t_in itself when the ray enters at or past the surface) or `None`, and the
/// evaluations it took. GPU twin: `root_in_cell` in shaders/interp.wgsl (on the cell's ray
/// polynomial in s ∈ [0, 1]).
#[allow(clippy::too_many_arguments)]
pub fn root_in_cell(
    mut phi: impl FnMut(f64) -> f64,
    phi_d: impl FnMut(f64) -> (f64, f64),
    t_in: f64,
    t_out: f64,
    f_in: f64,
    d_in: f64,
    guess: Option<f64>,
    tol: f64,
) -> (Option<f64>, u32) {
    if f_in <= 0.0 {
        return (Some(t_in), 0);
    }
    let f_out = phi(t_out);
    if f_out <= 0.0 {
        // Case 1: a root is bracketed.
        let (r, n) = newton_bracketed(phi_d, t_in, t_out, f_in, f_out, guess, tol);
        return (Some(r), 1 + n);
    }
    if d_in >= 0.0 {
        // Case 2: moving away from the surface.
        return (None, 1);
    }
    // Case 3: approaching; look for the minimum, and a crossing on the way.
    let (res, n) = golden_section_min(&mut phi, t_in, t_out, 1e-4 * (t_out - t_in));
    match res {
        MinSearch::Crossed { t, value } => {
            let (r, m) = newton_bracketed(phi_d, t_in, t, f_in, value, guess, tol);
            (Some(r), 1 + n + m)
        }
        MinSearch::Positive { .. } => (None, 1 + n),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `root_in_cell` on phi(t) = a·(t − r1)(t − r2) + e, its four cases.
    #[test]
    fn root_in_cell_cases() {
        let run = |f: fn(f64) -> f64, df: fn(f64) -> f64| {
            let (fi, di) = (f(0.0), df(0.0));
            root_in_cell(f, |t| (f(t), df(t)), 0.0, 1.0, fi, di, None, 1e-12)
        };
        // Entering at or past the surface: t_in itself, no evaluation.
        assert_eq!(run(|t| t - 0.5, |_| 1.0), (Some(0.0), 0));
        // Case 1, bracketed: phi = 0.3 − t, root 0.3.
        let (r, _) = run(|t| 0.3 - t, |_| -1.0);
        assert!((r.unwrap() - 0.3).abs() < 1e-10);
        // Case 2, moving away: phi = 0.2 + t.
        assert_eq!(run(|t| 0.2 + t, |_| 1.0).0, None);
        // Case 3, approaching, dipping below zero inside the cell: (t − 0.5)² − 0.01 has roots
        // 0.4 and 0.6; the first crossing is 0.4.
        let (r, _) = run(|t| (t - 0.5) * (t - 0.5) - 0.01, |t| 2.0 * (t - 0.5));
        assert!((r.unwrap() - 0.4).abs() < 1e-9, "{r:?}");
        // Case 3, approaching but the minimum stays positive: (t − 0.5)² + 0.01.
        let (r, n) = run(|t| (t - 0.5) * (t - 0.5) + 0.01, |t| 2.0 * (t - 0.5));
        assert_eq!(r, None);
        assert!(n > 10, "the minimum search ran ({n} evaluations)");
    }

    #[test]
    fn newton_finds_cubic_root() {
        // f = 1 − x³ on [0, 2]: root at 1, f(0) > 0 ≥ f(2).
        let f = |x: f64| (1.0 - x * x * x, -3.0 * x * x);
        let (r, n) = newton_bracketed(f, 0.0, 2.0, 1.0, -7.0, None, 1e-12);
        assert!((r - 1.0).abs() < 1e-10 && n < 20);
        // A good guess converges in few steps.
        let (r2, n2) = newton_bracketed(f, 0.0, 2.0, 1.0, -7.0, Some(0.999), 1e-12);
        assert!((r2 - 1.0).abs() < 1e-10 && n2 <= n);
    }

    #[test]
    fn newton_never_leaves_the_bracket() {
        // f = atan(−x + 0.3) has Newton overshoots from far guesses; zero derivative nowhere.
        let f = |x: f64| ((0.3 - x).atan(), -1.0 / (1.0 + (0.3 - x).powi(2)));
        let (r, _) = newton_bracketed(f, -10.0, 10.0, f(-10.0).0, f(10.0).0, Some(9.0), 1e-12);
        assert!((r - 0.3).abs() < 1e-9);
        // Flat derivative at the guess: falls back to bisection.
        let g = |x: f64| (0.25 - x * x, -2.0 * x);
        let (r, _) = newton_bracketed(g, -0.0, 1.0, 0.25, -0.75, Some(1e-300), 1e-12);
        assert!((r - 0.5).abs() < 1e-9);
    }

    #[test]
    fn golden_finds_minimum_or_crossing() {
        let (res, _) = golden_section_min(|x| (x - 0.3).powi(2) + 0.1, 0.0, 1.0, 1e-9);
        match res {
            MinSearch::Positive { t, value } => {
                assert!((t - 0.3).abs() < 1e-6 && (value - 0.1).abs() < 1e-9)
            }
            _ => panic!("expected a positive minimum"),
        }
        let (res, _) = golden_section_min(|x| (x - 0.6).powi(2) - 0.01, 0.0, 1.0, 1e-9);
        match res {
            MinSearch::Crossed { t, value } => assert!(value <= 0.0 && (t - 0.6).abs() <= 0.1),
            _ => panic!("expected a crossing"),
        }
    }
}
