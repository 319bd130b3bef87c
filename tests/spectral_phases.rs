//! The phase timing of `bench lowrank --phases` (crossnorm::linear::solve::phases): it
//! counts every pixel's phases and fallbacks consistently and changes no result. Alone
//! in its test binary, because the totals are process-wide.
mod common;

use common::critic::critic_like;
use crossnorm::linear::solve::phases::{self, Count, Phase};
use crossnorm::linear::{Axis, Grid, Prepared, RatePath, SolveSettings};

#[test]
fn phases_count_every_pixel_and_change_no_result() {
    // The dead feature makes Â defective at many pixels, so some expansions are
    // refused and those pixels take the dense power.
    let p = critic_like(48, 400, 120, 0.9, Some(5), 1);
    let axis = Axis {
        lo: -1.0,
        hi: 2.0,
        count: 8,
    };
    let grid = Grid::new(&axis, &axis);
    let settings = SolveSettings {
        iters: 5_000,
        ..SolveSettings::default()
    };
    let solve = || {
        let prepared = Prepared::with_rate_path(&p, RatePath::Spectral);
        let out = grid.solve_prepared(&prepared, &settings, &|_| {});
        (out, prepared.spectral_count())
    };
    let (plain, _) = solve();
    phases::enable(true);
    let (timed, theta_spectral) = solve();
    let (totals, counts) = phases::totals();
    phases::enable(false);

    for (a, b) in plain.pixels.iter().zip(&timed.pixels) {
        assert_eq!(a.ln_vbar.to_bits(), b.ln_vbar.to_bits());
        assert_eq!(a.rate.to_bits(), b.rate.to_bits());
        assert_eq!(a.raw_rate.to_bits(), b.raw_rate.to_bits());
    }
    let calls = |ph: Phase| totals.iter().find(|t| t.phase == ph).unwrap().calls as usize;
    let count = |c: Count| counts.iter().find(|t| t.0 == c).unwrap().2 as usize;
    let px = grid.len();
    assert_eq!(calls(Phase::System), px);
    assert_eq!(calls(Phase::Visibility), px);
    // Every pixel off α = β = 0 (none on this 8 × 8 grid) solves its roots, certifies and
    // expands them; θ_T comes from the expansion or the dense power, never both.
    assert_eq!(calls(Phase::Roots), px);
    assert_eq!(calls(Phase::Certificate), px);
    assert_eq!(calls(Phase::Expansion), px);
    assert_eq!(calls(Phase::Value), theta_spectral);
    assert_eq!(calls(Phase::Value) + calls(Phase::Power), px);
    assert!(
        calls(Phase::Power) > 0,
        "the defective pixels must take the power"
    );
    // Refused expansions are the dense power's pixels (at most: a non-finite
    // intermediate refuses without a count).
    let refused =
        count(Count::SpanRefused) + count(Count::ClusterRefused) + count(Count::CancelRefused);
    assert!(
        refused > 0 && refused <= calls(Phase::Power),
        "{refused} refused"
    );
    // Each of the k − (inert features) roots is updated at least once per pixel.
    let roots = p.k() - timed.inert_features;
    assert!(count(Count::RootUpdates) >= px * roots);
    assert!(totals.iter().all(|t| t.seconds >= 0.0));

    // Off again: nothing is added.
    solve();
    let (totals, counts) = phases::totals();
    assert!(totals.iter().all(|t| t.calls == 0 && t.seconds == 0.0));
    assert!(counts.iter().all(|c| c.2 == 0));
}
