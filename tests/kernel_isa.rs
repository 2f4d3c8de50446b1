//! The AVX2 build of the pair kernel must give the same bits as the baseline (SSE2)
//! build: same IEEE 754 operations in the same order, no fused multiply-adds. Compared on
//! both of the kernel's paths: with the ledger on every pair takes the scalar path
//! (`kernel::pair_scalar`); with it off, as in production runs, most take the four-lane
//! path (`kernel::pair_batch`), whose lane types the AVX2 build turns into 256-bit
//! operations and the baseline build into pairs of 128-bit ones (`docs/engine.md`).

mod common;

use dustcal::engine::effects::{Effects, Glue};
use dustcal::engine::kernel::Isa;
use nalgebra::Vector3;

/// Positions, velocities, angular velocities and the ledger total after the run, and the
/// contact updates over the run: all of them, and those finished on the lane path.
struct State {
    pos: Vec<Vector3<f64>>,
    vel: Vec<Vector3<f64>>,
    omega: Vec<Vector3<f64>>,
    ledger_total: f64,
    active: u64,
    batched: u64,
}

fn run(baseline: bool, fx: Effects) -> State {
    let mut sim = common::bam_simulation(1500, 3, fx);
    sim.kernel.isa = if baseline { Isa::Baseline } else { Isa::Detect };
    if fx.glue.is_some() {
        common::glue_plate_below(&mut sim);
    }
    // Kick the cake so that every spring and limit works.
    sim.set_velocities(common::index_kick(sim.len(), 200.0));
    let (mut active, mut batched) = (0, 0);
    for _ in 0..300 {
        sim.step().unwrap();
        active += sim.last_tally.active;
        batched += sim.last_tally.batched;
    }
    State {
        pos: sim.pos.clone(),
        vel: sim.vel.clone(),
        omega: sim.omega.clone(),
        ledger_total: sim.ledger.total(),
        active,
        batched,
    }
}

/// Every effect set, each run once per build.
#[test]
fn avx2_and_baseline_kernels_give_the_same_bits() {
    assert!(
        std::arch::is_x86_feature_detected!("avx2"),
        "this CPU has no AVX2: both runs would take the baseline build"
    );
    let sets = [
        (
            "ledger on (scalar path)",
            Effects {
                ledger: true,
                ..Effects::default()
            },
        ),
        ("production effects (lane path)", Effects::default()),
        (
            "production effects with a glued plate (lane path)",
            Effects {
                glue: Some(Glue::default()),
                ..Effects::default()
            },
        ),
    ];
    let bits = |v: &[Vector3<f64>]| -> Vec<u64> {
        v.iter()
            .flat_map(|x| x.iter().map(|c| c.to_bits()))
            .collect()
    };
    for (name, fx) in sets {
        let a = run(true, fx);
        let b = run(false, fx);
        // The first differing value, if any (a whole bit vector is unreadable).
        let first = |x: &[Vector3<f64>], y: &[Vector3<f64>]| {
            bits(x).iter().zip(bits(y)).position(|(p, q)| *p != q)
        };
        assert_eq!(first(&a.pos, &b.pos), None, "{name}: positions differ");
        assert_eq!(first(&a.vel, &b.vel), None, "{name}: velocities differ");
        assert_eq!(
            first(&a.omega, &b.omega),
            None,
            "{name}: angular velocities differ"
        );
        assert_eq!(
            a.ledger_total.to_bits(),
            b.ledger_total.to_bits(),
            "{name}: ledger totals differ"
        );
        // Which path ran, counted by the kernel (`Tally::batched`): none of the updates
        // with the ledger on; with it off most of them, in both builds alike (measured
        // 569 330 of 655 805 and 573 411 of 661 430, 87 %; bound 80 %: the rest are
        // makes, breaks, limits and chunk tails, which take the scalar path).
        for (build, s) in [("baseline", &a), ("AVX2", &b)] {
            if fx.ledger {
                assert_eq!(
                    s.batched, 0,
                    "{name}, {build}: the ledger run batched pairs"
                );
            } else {
                assert!(
                    s.batched * 10 > s.active * 8,
                    "{name}, {build}: only {} of {} contact updates on the lane path",
                    s.batched,
                    s.active
                );
            }
        }
        assert_eq!((a.active, a.batched), (b.active, b.batched), "{name}");
        // The kick really moved the cake (the comparison is not of a resting state).
        let moved = a.vel.iter().filter(|v| v.norm() > 1.0).count();
        assert!(
            moved > 100,
            "{name}: only {moved} grains move faster than 1 cm/s"
        );
    }
}
