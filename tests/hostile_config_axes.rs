//! Errors that name the wrong thing: an estimator field reported at a key of the same name in
//! another table, and an all-zero actuation row reported as thrust whatever its axis.

use std::path::Path;

use nfft::allocate::controllability::{axis_to_drop, row_scales};
use nfft::allocate::{ActuationMatrix, MaxAuthority, ProgramSettings};
use nfft::estimate::config::EstimatorConfig;

#[test]
fn an_estimator_error_names_the_line_of_its_own_table() {
    let text = "[effectiveness]\np0 = 1.0\n\n[neural_fly]\nq = 0.5\np0 = -2.0\n";
    let err = EstimatorConfig::parse(text, Path::new("tuning.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with("tuning.toml:6: field `neural_fly.p0`"),
        "{err}"
    );
}

/// A quad-X's B0 with the row of `axis` (0 thrust, 1 roll, 2 pitch, 3 yaw) zeroed.
fn b0_without(row: usize) -> ActuationMatrix {
    let rows = [
        [1.0, 1.0, 1.0, 1.0],
        [-0.2, 0.2, 0.2, -0.2],
        [0.2, -0.2, 0.2, -0.2],
        [0.05, 0.05, -0.05, -0.05],
    ];
    ActuationMatrix::from_fn(4, |r, c| if r == row { 0.0 } else { rows[r][c] })
}

#[test]
fn an_all_zero_row_is_reported_for_its_own_axis() {
    for (row, name) in [(0, "thrust"), (1, "roll"), (2, "pitch"), (3, "yaw")] {
        let b0 = b0_without(row);
        let err = MaxAuthority::new(&b0, ProgramSettings::default())
            .err()
            .unwrap_or_else(|| panic!("row {row} zero was accepted"))
            .to_string();
        assert!(
            err.starts_with(&format!("{name} is not controllable")),
            "row {row}: {err}"
        );
        let scales = row_scales(&b0);
        let err = axis_to_drop(&b0, &scales, 1e3).unwrap_err().to_string();
        assert!(
            err.starts_with(&format!("{name} is not controllable")),
            "row {row}: {err}"
        );
    }
}
