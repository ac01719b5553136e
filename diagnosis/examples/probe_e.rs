fn main() {
    let path = std::env::args().nth(1).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let log = twip_model::runlog::RunLog::parse(&text, 10).unwrap();
    let p = twip_model::Params::thesis();
    let d = twip_diagnosis::prepared::Prepared::new(&log, &p);
    let e = &d.external_torque;
    let mut s = e.clone();
    s.sort_by(f64::total_cmp);
    let med = s[s.len() / 2];
    let mut dev: Vec<f64> = e.iter().map(|v| (v - med).abs()).collect();
    dev.sort_by(f64::total_cmp);
    println!(
        "median {med:.4} sigma {:.4} max {:.3} min {:.3}",
        1.4826 * dev[dev.len() / 2],
        s[s.len() - 1],
        s[0]
    );
    let from: usize = std::env::args()
        .nth(2)
        .map(|a| a.parse().unwrap())
        .unwrap_or(4900);
    for k in (from..from + 600).step_by(20) {
        println!(
            "{:.3} E {:.3} v {:.2} tilt {:.4}",
            d.t[k], e[k], d.v[k], d.y[k][0]
        );
    }
    println!("{:?}", d.disturbances);
}
