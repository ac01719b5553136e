use twip_diagnosis::predict::*;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let text = std::fs::read_to_string(&a[1]).unwrap();
    let log = twip_model::runlog::RunLog::parse(&text, 10).unwrap();
    let p = twip_model::Params::thesis();
    let d = Prepared::new(&log, &p);
    let m = Nominal::new(&p);
    let starts = window_starts(&d, 0, d.len(), 50, 250);
    for w in [0.0, 0.01, 0.02, 0.03, 0.035, 0.0396, 0.045, 0.05] {
        let e = EffectParams {
            backlash: w,
            ..Default::default()
        };
        let s = predict_windows(&d, &m, &e, &starts, 250);
        println!(
            "{w:.4} {:?} {:.4}",
            s.nrmse(&d.std).map(|v| (v * 1e4).round() / 1e4),
            s.total(&d.std)
        );
    }
}
