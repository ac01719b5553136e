fn main() {
    let seed: u64 = std::env::args().nth(1).unwrap().parse().unwrap();
    let g = twip_truthgen::generate(
        &twip_model::Params::thesis(),
        &twip_truthgen::Truth {
            gyro_bias: -0.0257,
            ..Default::default()
        },
        &twip_truthgen::Run {
            duration_s: 20.0,
            seed,
            pushes: true,
        },
    );
    for p in g.pushes {
        println!("{p:?}");
    }
}
