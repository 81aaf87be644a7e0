//! The paper's Table 5 for our solver: mean and standard deviation of the Euler angles of `R_ic` over
//! noisy trials, per group, on synthetic System 1 data (12 views x 10 plumb lines, 1 px endpoint noise).
//!
//! Run: `cargo run --release --example table5 [trials_per_group]`. Prints Markdown.

use plumbline::geometry::rotation::{rotation_angle_between, EulerZyx};
use plumbline::solve::{calibrate, SolverOptions};
use plumbline::synth::{self, SceneOptions};

const GROUPS: u64 = 5;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let trials: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(50);
    let camera = synth::system1_camera(true);
    let truth = synth::system1_r_ic();
    let readings = synth::system1_readings();
    let e_true = EulerZyx::from_matrix(&truth)
        .as_vector()
        .map(f64::to_degrees);
    println!(
        "True Euler ZYX (deg): yaw {:.4}, pitch {:.4}, roll {:.4}; {trials} trials per group, 12 views x 10 lines, 1 px\n",
        e_true.x, e_true.y, e_true.z
    );
    println!("| group | yaw mean | pitch mean | roll mean | yaw std | pitch std | roll std | reported std (y/p/r) | median error |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut avg_std = [0.0; 3];
    let mut all_errors = Vec::new();
    for group in 0..GROUPS {
        let mut angles = Vec::new();
        let mut reported = [0.0; 3];
        let mut errors = Vec::new();
        for t in 0..trials {
            let (views, _) = synth::synthetic_observations(
                &camera,
                &truth,
                &readings,
                &SceneOptions::default(),
                group * 1_000_000 + t,
            )?;
            let cal = calibrate(&camera, &views, &SolverOptions::default())?;
            angles.push(cal.euler.as_vector().map(f64::to_degrees));
            for (r, s) in reported.iter_mut().zip(cal.euler_std.iter()) {
                *r += s.to_degrees() / trials as f64;
            }
            errors.push(rotation_angle_between(&cal.r_ic, &truth).to_degrees());
        }
        let n = angles.len() as f64;
        let mean = angles.iter().sum::<nalgebra::Vector3<f64>>() / n;
        let std: Vec<f64> = (0..3)
            .map(|k| {
                (angles.iter().map(|a| (a[k] - mean[k]).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
            })
            .collect();
        for k in 0..3 {
            avg_std[k] += std[k] / GROUPS as f64;
        }
        errors.sort_by(f64::total_cmp);
        let med = errors[errors.len() / 2];
        all_errors.extend(errors);
        println!(
            "| {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} / {:.4} / {:.4} | {:.4} |",
            group + 1, mean.x, mean.y, mean.z, std[0], std[1], std[2], reported[0], reported[1], reported[2], med
        );
    }
    all_errors.sort_by(f64::total_cmp);
    println!(
        "| AVE | | | | {:.4} | {:.4} | {:.4} | | {:.4} |",
        avg_std[0],
        avg_std[1],
        avg_std[2],
        all_errors[all_errors.len() / 2]
    );
    println!("\nPaper, Table 5 (b), AVE standard deviation: yaw 0.9276, pitch 0.4029, roll 1.0732 (degrees).");
    Ok(())
}
