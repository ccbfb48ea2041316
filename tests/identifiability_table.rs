//! Issue 16's identifiability conditions for the shipped octocopter, computed from its own
//! fault model (estimate/identifiability.rs) and the rows' noise measured in its healthy closed
//! loop (tests/closed_loop_support): for every pair of motors at 25 %, 50 % and 70 % kept, in
//! hover and at 7.5 m/s, the explanation by one or two other motors nearest to it and how many
//! σ of each row's noise one sample separates them by. docs/estimator.md ("Identifiability
//! without rpm") carries the table this prints. Seeded, in simulated time: deterministic.

#![allow(clippy::needless_range_loop)]

mod closed_loop_support;

use closed_loop_support::{fly, octocopter, Flight, M};
use nalgebra::Vector3;
use nfft::estimate::identifiability::{nearest_alternative, nearest_single, Condition, Nearest};
use nfft::estimate::rotor_drag::RotorDrag;

const FRACTIONS: [f64; 3] = [0.25, 0.5, 0.7];
/// Twins fly commands a few 1e-3 apart in hover, so their wrenches differ by a few hundredths of
/// a σ per sample.
const TWIN_SIGMA: f64 = 0.1;
/// The last this many seconds of a healthy flight give the commands and the noise.
const WINDOW_S: f64 = 2.0;
/// The noise is what is left of each row about its mean over blocks this long: φâ and the
/// thrust calibration follow slower changes (aerodynamics, battery).
const BLOCK_S: f64 = 0.25;
/// Flight::forward's airspeed in body axes at yaw 0: 7.5 m/s north in a (−2, 2, 0) m/s wind,
/// the tilt left out.
const AIR_BODY_MPS: [f64; 3] = [9.5, -2.0, 0.0];

struct Healthy {
    u: Vec<f64>,
    sigma: [f64; 4],
}

fn healthy(forward: bool) -> Healthy {
    let mut f = if forward {
        Flight::forward(1601)
    } else {
        Flight::hover(1601)
    };
    f.duration_s = 8.0;
    let from = f.duration_s - WINDOW_S;
    let mut u = [0.0; M];
    let mut n = 0.0;
    let mut blocks: Vec<Vec<[f64; 4]>> = Vec::new();
    fly(&f, |r| {
        if r.t_s < from {
            return;
        }
        for i in 0..M {
            u[i] += r.u[i];
        }
        n += 1.0;
        let k = ((r.t_s - from) / BLOCK_S) as usize;
        if blocks.len() <= k {
            blocks.push(Vec::new());
        }
        let y = r.est.residual_wrench;
        blocks[k].push([y[0], y[1], y[2], y[3]]);
    });
    assert!(n > 100.0, "the healthy flight gave {n} updates");
    let mut ss = [0.0; 4];
    let mut count = 0.0;
    for b in blocks.iter().filter(|b| b.len() > 1) {
        let len = b.len() as f64;
        for r in 0..4 {
            let mean = b.iter().map(|y| y[r]).sum::<f64>() / len;
            ss[r] += b.iter().map(|y| (y[r] - mean).powi(2)).sum::<f64>();
        }
        count += len;
    }
    Healthy {
        u: u.iter().map(|s| s / n).collect(),
        sigma: ss.map(|s| (s / count).sqrt()),
    }
}

fn thrust_columns() -> Vec<[f64; 4]> {
    let b0 = octocopter().b0();
    (0..M)
        .map(|i| [b0[(0, i)], b0[(1, i)], b0[(2, i)], b0[(3, i)]])
        .collect()
}

fn drag_columns(u: &[f64], forward: bool) -> Vec<[f64; 4]> {
    if !forward {
        return vec![[0.0; 4]; M];
    }
    let vehicle = octocopter();
    let mut uu = [0.0; nfft::model::MAX_MOTORS];
    let mut thrust = [0.0; nfft::model::MAX_MOTORS];
    for i in 0..M {
        uu[i] = u[i];
        thrust[i] = u[i] * vehicle.rotors()[i].max_thrust_n;
    }
    let mut out = [[0.0; 4]; nfft::model::MAX_MOTORS];
    let air = Vector3::new(AIR_BODY_MPS[0], AIR_BODY_MPS[1], AIR_BODY_MPS[2]);
    RotorDrag::from_vehicle(&vehicle).columns(&air, &uu, &thrust, &mut out);
    out[..M].to_vec()
}

fn motors(set: u16) -> String {
    (0..M)
        .filter(|&i| set & (1 << i) != 0)
        .map(|i| (i + 1).to_string())
        .collect::<Vec<_>>()
        .join("+")
}

struct Row {
    pair: (usize, usize),
    fraction: f64,
    nearest: Nearest,
    single: Nearest,
}

/// The nearest explanation of every pair at every fraction, and the nearest single motor,
/// in (pair, fraction) order.
fn table(forward: bool) -> (Healthy, Vec<Row>) {
    let h = healthy(forward);
    let a = thrust_columns();
    let d = drag_columns(&h.u, forward);
    let c = Condition {
        thrust: &a,
        drag: &d,
        u: &h.u,
        sigma: h.sigma,
    };
    let mut out = Vec::new();
    for i in 0..M {
        for j in i + 1..M {
            for &fr in &FRACTIONS {
                let mut eta = vec![1.0; M];
                eta[i] = fr;
                eta[j] = fr;
                out.push(Row {
                    pair: (i + 1, j + 1),
                    fraction: fr,
                    nearest: nearest_alternative(&c, &eta).expect("a failure to explain"),
                    single: nearest_single(&c, &eta).expect("a failure to explain"),
                });
            }
        }
    }
    (h, out)
}

fn etas(n: &Nearest) -> String {
    (0..M)
        .filter(|&i| n.motors & (1 << i) != 0)
        .map(|i| format!("{:.2}", n.eta[i]))
        .collect::<Vec<_>>()
        .join(", ")
}

fn print(label: &str, h: &Healthy, t: &[Row]) {
    println!(
        "{label}: σ thrust {:.3} N, roll {:.4}, pitch {:.4}, yaw {:.4} N·m; u {:?}",
        h.sigma[0],
        h.sigma[1],
        h.sigma[2],
        h.sigma[3],
        h.u.iter()
            .map(|u| (u * 1000.0).round() / 1000.0)
            .collect::<Vec<_>>()
    );
    println!(
        "| pair | kept | nearest | its η | Δthrust N | Δroll, Δpitch N·m | Δyaw N·m | σ per sample | nearest single, η | σ per sample |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for r in t {
        let n = &r.nearest;
        println!(
            "| {}+{} | {} | {} | {} | {:+.2} | {:+.3}, {:+.3} | {:+.3} | {:.2} | {} at {} | {:.1} |",
            r.pair.0,
            r.pair.1,
            r.fraction,
            motors(n.motors),
            etas(n),
            n.difference[0],
            n.difference[1],
            n.difference[2],
            n.difference[3],
            n.separation_sigma,
            motors(r.single.motors),
            etas(&r.single),
            r.single.separation_sigma
        );
    }
}

const TWINS: [(usize, usize); 4] = [(1, 2), (7, 8), (3, 6), (4, 5)];
/// The outboard same-spin neighbours, which the pair table names wrong at 7.5 m/s as the
/// inboard rotor between them (3 + 4 as 8, 3 + 5 as 1, 4 + 6 as 2, 5 + 6 as 7).
const OUTBOARD_NEIGHBOURS: [(usize, usize); 4] = [(3, 4), (3, 5), (4, 6), (5, 6)];

#[test]
fn only_the_twins_cannot_be_told_apart_and_the_wrong_singles_at_speed_are_not_near_ones() {
    for forward in [false, true] {
        let (h, t) = table(forward);
        print(if forward { "7.5 m/s" } else { "hover" }, &h, &t);
        for r in &t {
            let (a, b) = r.pair;
            let s = r.nearest.separation_sigma;
            if TWINS.contains(&r.pair) {
                // Exactly ambiguous: the other twin pair at the same loss. At speed their
                // drag and commands differ by a little.
                let tol = if forward {
                    4.0 * TWIN_SIGMA
                } else {
                    TWIN_SIGMA
                };
                assert!(
                    s < tol,
                    "{a}+{b} at {}: a twin pair, yet {:?}",
                    r.fraction,
                    r.nearest
                );
            } else {
                // Every other pair is told apart by its wrench alone, by more than 0.75 σ of
                // the rows' noise per sample (the least: 1+7, 1+8, 2+7, 2+8 at 70 %, 0.81–1.00,
                // by yaw alone against an unequal loss of the outboard twins).
                assert!(s > 0.75, "{a}+{b} at {}: {:?}", r.fraction, r.nearest);
            }
            if forward && OUTBOARD_NEIGHBOURS.contains(&r.pair) && r.fraction < 0.6 {
                // At 25 % and 50 % kept, the single the closed loop names first cannot make
                // their moment even dead, and is ≥ 9 σ per sample from them once the filters
                // have settled: naming it is the onset's transient, not a wrench alike. (At
                // 70 % it can, at 2.4–2.7 σ: thrust and yaw only.)
                assert!(
                    r.single.separation_sigma > 8.0,
                    "{a}+{b} at {}: {:?}",
                    r.fraction,
                    r.single
                );
            }
        }
    }
}
