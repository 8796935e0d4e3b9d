//! The filter's consistency over seeded Monte Carlo runs: the plant's sensor models measure a
//! smooth 3-D trajectory (turning, climbing, rolling and pitching), the filter fuses them, and
//! the normalised estimation error squared (NEES) of position, velocity and attitude, averaged
//! over 50 runs, stays within its 95 % chi-square bounds.

use estimator::eskf::{Eskf, Fusion, InitialSigma, Noise, Nominal};
use nalgebra::Vector3;
use plant::dynamics::rotation;
use plant::sensors::barometer::Barometer;
use plant::sensors::fix::Fix;
use plant::sensors::imu::Imu;
use plant::sensors::magnetometer::Magnetometer;
use plant::sensors::{Kinematics, Stream};
use shared_types::config::{
    BarometerConfig, BarometerPart, FixConfig, FixSource, ImuConfig, ImuPart, MagnetometerConfig,
    MagnetometerPart,
};

const DT: f64 = 0.001;
const G: f64 = 9.81;
const RUNS: u64 = 50;
const SECONDS: f64 = 20.0;

/// The true kinematics at time t: a figure-eight that climbs and sinks, with a yaw that
/// swings and a roll and pitch of a few degrees, all smooth.
fn truth(t: f64) -> Kinematics {
    let w = 0.6;
    let (s1, c1) = (w * t).sin_cos();
    let (s2, c2) = (2.0 * w * t).sin_cos();
    let position = [4.0 * s1, 2.0 * s2, 2.0 + 0.5 * s1];
    let velocity = [4.0 * w * c1, 4.0 * w * c2, 0.5 * w * c1];
    let acceleration = [-4.0 * w * w * s1, -8.0 * w * w * s2, -0.5 * w * w * s1];
    let euler = [0.08 * s2, 0.06 * c1, 0.8 * s1];
    let rates = [0.16 * w * c2, -0.06 * w * s1, 0.8 * w * c1];
    // omega = W(alpha) alpha_dot, the inverse of eq. (5).
    let (sp, cp) = euler[0].sin_cos();
    let (st, ct) = euler[1].sin_cos();
    let body_rates = [
        rates[0] - st * rates[2],
        cp * rates[1] + sp * ct * rates[2],
        -sp * rates[1] + cp * ct * rates[2],
    ];
    Kinematics {
        position,
        velocity,
        acceleration,
        euler,
        body_rates,
    }
}

struct Outcome {
    /// Per check time: NEES of position, velocity, attitude.
    nees: Vec<[f64; 3]>,
    gated: u64,
}

fn run(seed: u64) -> Outcome {
    let imu_cfg = ImuConfig::of(ImuPart::Icm42688);
    // The filter's measurement models are white: a white fix (GNSS-class spread, 0.1 s late),
    // a barometer without drift, a magnetometer without hard iron.
    let fix_cfg = FixConfig {
        noise: [0.5, 0.8],
        correlation_time: 0.0,
        ..FixConfig::of(FixSource::Gnss)
    };
    let baro_cfg = BarometerConfig {
        drift: 0.0,
        ..BarometerConfig::of(BarometerPart::Ms5611)
    };
    let mag_cfg = MagnetometerConfig {
        hard_iron: [0.0; 3],
        ..MagnetometerConfig::of(MagnetometerPart::Ist8310)
    };
    let mut imu = Imu::new(&imu_cfg, Stream::new(seed, 1), DT, G);
    let mut baro = Barometer::new(&baro_cfg, Stream::new(seed, 2), 0.02);
    let mut mag = Magnetometer::new(&mag_cfg, Stream::new(seed, 3));
    let latency = 100;
    let mut fix = Fix::new(&fix_cfg, Stream::new(seed, 4), 0.1, latency, 100);
    let noise = Noise {
        gyro_density: imu_cfg.gyro_noise_density,
        accel_density: imu_cfg.accel_noise_density,
        gyro_walk: imu_cfg.gyro_bias_random_walk,
        accel_walk: imu_cfg.accel_bias_random_walk,
        fix: fix_cfg.noise,
        fix_correlation: fix_cfg.correlation_time,
        fix_latency: latency as f64 * DT,
        altitude: baro_cfg.noise,
        magnetometer: mag_cfg.noise,
        mag_walk: 0.0,
        gravity: G,
    };
    let sigma = InitialSigma {
        position: 0.3,
        velocity: 0.1,
        attitude: 0.03,
        accel_bias: imu_cfg.accel_turn_on_bias,
        gyro_bias: imu_cfg.gyro_turn_on_bias,
        mag_bias: 1e-6,
    };
    // The initial estimate: the truth plus an error drawn from the initial uncertainty.
    let start = truth(0.0);
    let draw = Stream::new(seed, 99);
    let e = |i: u64, s: f64| s * draw.once(i);
    let mut initial = Nominal::at(
        [0, 1, 2].map(|i| start.position[i as usize] + e(i, sigma.position)),
        [0, 1, 2].map(|i| start.velocity[i as usize] + e(3 + i, sigma.velocity)),
        start.euler,
    );
    initial.attitude *= nalgebra::UnitQuaternion::from_scaled_axis(Vector3::new(
        e(6, sigma.attitude),
        e(7, sigma.attitude),
        e(8, sigma.attitude),
    ));
    let mut f = Eskf::new(initial, sigma, noise, 0, latency as usize + 10);
    let ticks = (SECONDS / DT) as u64;
    let mut nees = Vec::new();
    let mut gated = 0;
    for k in 0..ticks {
        let t = k as f64 * DT;
        let t_ns = k * 1_000_000;
        // The IMU's sample of the interval [t, t + dt], taken at its middle, drives the
        // prediction to t + dt.
        let mid = truth(t + 0.5 * DT);
        let s = imu.sample(k, t_ns, &rotation(&mid.euler), &mid);
        f.predict(s.gyro, s.accel, DT, t_ns + 1_000_000, s.saturated);
        // The other sensors at t + dt.
        let now = truth(t + DT);
        let k1 = k + 1;
        let mut outcome = Fusion::Refused;
        if k1 % 20 == 0 {
            outcome = f.fuse_altitude(baro.sample(k1, 0, &now).altitude);
        }
        if k1 % 10 == 0 {
            let m = mag.sample(k1, 0, &rotation(&now.euler));
            outcome = f.fuse_magnetometer(m.field, mag_cfg.field);
        }
        if let Some(r) = fix.step(k1, DT, &now) {
            outcome = f.fuse_position(r.measured_ns, r.position);
        }
        if matches!(outcome, Fusion::Gated { .. }) {
            gated += 1;
        }
        if k1 % 500 == 0 && t >= 2.0 {
            let errors = f.errors(now.position, now.velocity, now.euler);
            nees.push([0, 1, 2].map(|b| f.nees(3 * b, &errors[b])));
        }
    }
    Outcome { nees, gated }
}

/// The chi-square quantile of `k` degrees of freedom at the standard normal quantile `z`
/// (Wilson-Hilferty).
fn chi_square(k: f64, z: f64) -> f64 {
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + z * a.sqrt()).powi(3)
}

#[test]
fn the_average_nees_of_fifty_seeded_runs_is_within_its_95_percent_bounds() {
    let outcomes: Vec<Outcome> = (0..RUNS).map(run).collect();
    let times = outcomes[0].nees.len();
    let dof = 3.0 * RUNS as f64;
    let (lo, hi) = (
        chi_square(dof, -1.959_96) / RUNS as f64,
        chi_square(dof, 1.959_96) / RUNS as f64,
    );
    let gated: u64 = outcomes.iter().map(|o| o.gated).sum();
    let mut report = String::new();
    for (b, name) in ["position", "velocity", "attitude"].iter().enumerate() {
        let averages: Vec<f64> = (0..times)
            .map(|i| outcomes.iter().map(|o| o.nees[i][b]).sum::<f64>() / RUNS as f64)
            .collect();
        let inside = averages.iter().filter(|a| (lo..=hi).contains(*a)).count();
        let mean = averages.iter().sum::<f64>() / times as f64;
        report += &format!(
            "{name}: mean ANEES {mean:.3}, {inside}/{times} check times within [{lo:.3}, {hi:.3}]\n"
        );
        assert!(
            inside as f64 >= 0.85 * times as f64 && (lo..=hi).contains(&mean),
            "{report}gated {gated}"
        );
    }
    eprintln!("{report}gated {gated}");
    assert!(gated < RUNS * 2, "gated {gated}");
}
