use twip_truthgen::*;
fn main() {
    let p = twip_model::Params::thesis();
    for (name, t) in [
        ("none", Truth::default()),
        (
            "bemf0.94",
            Truth {
                back_emf: 0.94,
                ..Default::default()
            },
        ),
        (
            "bemf1.5",
            Truth {
                back_emf: 1.5,
                ..Default::default()
            },
        ),
        (
            "dz1.0",
            Truth {
                deadzone: 1.0,
                ..Default::default()
            },
        ),
        (
            "delay15",
            Truth {
                delay: 0.015,
                ..Default::default()
            },
        ),
        (
            "lag20",
            Truth {
                lag: 0.02,
                ..Default::default()
            },
        ),
        (
            "gain0.8",
            Truth {
                voltage_gain: 0.8,
                ..Default::default()
            },
        ),
        (
            "coul0.2",
            Truth {
                coulomb: 0.2,
                ..Default::default()
            },
        ),
        (
            "gear0.04",
            Truth {
                gear: Some(Gear {
                    width: 0.04,
                    rotor_inertia: 0.02,
                    stiffness: 1000.0,
                    damping: 2.5,
                }),
                ..Default::default()
            },
        ),
        (
            "cog0.3",
            Truth {
                cogging: Some((0.3, 0.1)),
                ..Default::default()
            },
        ),
    ] {
        for seed in 1..=3 {
            let t0 = std::time::Instant::now();
            let g = generate(
                &p,
                &t,
                &Run {
                    duration_s: 20.0,
                    seed,
                    pushes: true,
                },
            );
            let n = g.log.rows.len();
            let vmax = g
                .log
                .rows
                .iter()
                .map(|r| r.voltage.abs())
                .fold(0.0, f64::max);
            let sat = g
                .log
                .rows
                .iter()
                .filter(|r| r.voltage.abs() >= 11.99)
                .count();
            let tmax = g.log.rows.iter().map(|r| r.tilt.abs()).fold(0.0, f64::max);
            let vsd = (g.log.rows.iter().map(|r| r.voltage.powi(2)).sum::<f64>() / n as f64).sqrt();
            println!(
                "{name:10} seed {seed}: {n} rows, {:.2} s, |V|max {vmax:.1} rms {vsd:.2} sat {sat}, tilt max {tmax:.3}, pushes {}",
                t0.elapsed().as_secs_f64(),
                g.pushes.len()
            );
        }
    }
}
#[allow(dead_code)]
fn pushes_of(seed: u64, truth: &Truth) -> Vec<Push> {
    generate(
        &twip_model::Params::thesis(),
        truth,
        &Run {
            duration_s: 20.0,
            seed,
            pushes: true,
        },
    )
    .pushes
}
