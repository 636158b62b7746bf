#[test]
#[ignore]
fn eval_time() {
    use taskplace::domain::{objective::Workspace, spec::JobSpec, task::Placement};
    for t in taskplace::experiments::EXPERIMENTS {
        let spec = JobSpec::from_json(t).unwrap();
        let p = spec.problem().unwrap();
        let mut ws = Workspace::new(&p);
        let n = 2000;
        let s = std::time::Instant::now();
        let mut acc = 0.0;
        for i in 0..n {
            let x = Placement::from([0.001 * i as f64, 0.0001 * i as f64, 0.0, 0.0]);
            acc += p.evaluate(&x, &mut ws).f2;
        }
        eprintln!("{:.1} us/eval ({acc})", s.elapsed().as_secs_f64() * 1e6 / n as f64);
    }
}
