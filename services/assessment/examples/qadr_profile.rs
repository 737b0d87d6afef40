use std::time::Instant;
use realfft::RealFftPlanner;
fn main() {
    if std::env::var("COLD").is_ok() {
        let n = 24000; let trials = 200;
        let data: Vec<Vec<f64>> = (0..trials*4).map(|t| (0..n).map(|i| if t % 4 == 2 { 1.0 } else if t % 4 == 3 { 0.0 } else { ((i * (t+3)) as f64 * 0.37).sin() }).collect()).collect();
        let p = dyad_assessment::Params::resonant(1.5, 0.6);
        for rep in 0..3 {
            let t0 = Instant::now();
            let mut v = 0.0;
            for t in 0..trials {
                let x = dyad_assessment::Input { sample_rate_hz: 200.0, fx: &data[4*t], fy: &data[4*t+1], lifted: Some(&data[4*t+2]), green: Some(&data[4*t+3]) };
                v += dyad_assessment::score(&x, &p, dyad_assessment::Method::Standard).unwrap().median_frequency_hz;
            }
            let t1 = Instant::now();
            for t in 0..trials {
                let x = dyad_assessment::Input { sample_rate_hz: 200.0, fx: &data[4*t], fy: &data[4*t+1], lifted: Some(&data[4*t+2]), green: Some(&data[4*t+3]) };
                dyad_assessment::input::validate_input(&x).unwrap();
            }
            let t2 = Instant::now();
            let mut s = 0.0;
            for t in 0..trials { for c in 0..4 { s += data[4*t+c].iter().sum::<f64>(); } }
            let t3 = Instant::now();
            println!("rep {rep}: score {:.1} us/trial, validate-only {:.1} us/trial, plain sum read {:.1} us/trial {v} {s}", (t1-t0).as_secs_f64()/trials as f64*1e6, (t2-t1).as_secs_f64()/trials as f64*1e6, (t3-t2).as_secs_f64()/trials as f64*1e6);
        }
        return;
    }
    for n in [600usize, 24000, 12000, 16384] { if std::env::var("ONLY").is_ok() { break; }
        let mut p = RealFftPlanner::<f64>::new();
        let plan = p.plan_fft_forward(n);
        let mut x: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut out = plan.make_output_vec();
        let mut scratch = plan.make_scratch_vec();
        let reps = 2_000_000 / n;
        let t = Instant::now();
        for _ in 0..reps { plan.process_with_scratch(&mut x, &mut out, &mut scratch).unwrap(); }
        println!("rfft {n}: {:.1} us", t.elapsed().as_secs_f64() / reps as f64 * 1e6);
    }
    for n in [600usize, 24000] { if std::env::var("ONLY").is_ok() && n == 600 { continue; }
        let fs = if n == 600 { 20.0 } else { 200.0 };
        let fx: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin() + (i as f64 * 0.01).cos()).collect();
        let fy: Vec<f64> = (0..n).map(|i| (i as f64 * 0.17).sin()).collect();
        let ones = vec![1.0; n]; let zeros = vec![0.0; n];
        let x = dyad_assessment::Input { sample_rate_hz: fs, fx: &fx, fy: &fy, lifted: Some(&ones), green: Some(&zeros) };
        let p = dyad_assessment::Params::resonant(1.5, 0.6);
        for m in [dyad_assessment::Method::Standard, dyad_assessment::Method::DynamicTasks] { if std::env::var("ONLY").is_ok() && m == dyad_assessment::Method::DynamicTasks { continue; }
            let reps = 2_000_000 / n;
            let t = Instant::now();
            for _ in 0..reps { std::hint::black_box(dyad_assessment::score(&x, &p, m).unwrap()); }
            println!("score {m} {n}: {:.1} us", t.elapsed().as_secs_f64() / reps as f64 * 1e6);
        }
    }
}
#[allow(dead_code)]
fn cold() {}
