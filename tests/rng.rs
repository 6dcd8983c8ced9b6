//! Philox streams: bit-identical on CPU and GPU, windows independent, and the right moments.

mod common;

use bel::Engine;

#[test]
fn uniforms_and_normals_are_bit_identical_on_cpu_and_gpu() {
    let cpu = Engine::cpu();
    for gpu in [common::gpu(), common::gpu_constrained()] {
        for &n in common::SIZES {
            for (seed, stream, counter) in [(0u64, 0u32, 0u64), (0xDEAD_BEEF_1234, 7, 1 << 40)] {
                let (u_c, u_g) =
                    (cpu.uniforms(seed, stream, counter, n).unwrap(), gpu.uniforms(seed, stream, counter, n).unwrap());
                assert_eq!(
                    u_c.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    u_g.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    "uniforms n={n}"
                );
                let (z_c, z_g) =
                    (cpu.normals(seed, stream, counter, n).unwrap(), gpu.normals(seed, stream, counter, n).unwrap());
                assert_eq!(
                    z_c.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    z_g.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    "normals n={n}"
                );
            }
        }
    }
}

#[test]
fn a_longer_fill_extends_a_shorter_one() {
    let cpu = Engine::cpu();
    let long = cpu.normals(3, 1, 2, 1000).unwrap();
    assert_eq!(&long[..37], &cpu.normals(3, 1, 2, 37).unwrap()[..]);
    assert_ne!(long, cpu.normals(3, 2, 2, 1000).unwrap(), "another stream differs");
    assert_ne!(long, cpu.normals(3, 1, 3, 1000).unwrap(), "another counter differs");
}

#[test]
fn moments_match_the_distributions() {
    let n = 1_000_000;
    let u: Vec<f64> = Engine::cpu().uniforms(42, 0, 0, n).unwrap().into_iter().map(f64::from).collect();
    let mean = u.iter().sum::<f64>() / n as f64;
    let var = u.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
    assert!((mean - 0.5).abs() < 2e-3 && (var - 1.0 / 12.0).abs() < 1e-3, "uniform mean {mean} var {var}");
    assert!(u.iter().all(|&x| x > 0.0 && x < 1.0));
    let z: Vec<f64> = Engine::cpu().normals(42, 0, 0, n).unwrap().into_iter().map(f64::from).collect();
    let m = z.iter().sum::<f64>() / n as f64;
    let v = z.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n as f64;
    let k = z.iter().map(|x| (x - m).powi(4)).sum::<f64>() / n as f64 / (v * v);
    assert!(m.abs() < 5e-3 && (v - 1.0).abs() < 5e-3 && (k - 3.0).abs() < 3e-2, "normal mean {m} var {v} kurtosis {k}");
    // Tail mass beyond 2 sigma: 4.55%.
    let tail = z.iter().filter(|x| x.abs() > 2.0).count() as f64 / n as f64;
    assert!((tail - 0.0455).abs() < 1e-3, "tail mass {tail}");
}
