//! Tracking a hybrid DBN, the job of `bel track`: a run of the bundled float switch (a tank
//! that may spring a leak, a level meter and a high-level switch read through a softmax) is
//! sampled, then filtered by Lerner's tracker and by the exact filter over every discrete
//! history, and P(leak) of the two printed side by side.
//!
//! ```sh
//! cargo run --release --example track [-- METHOD [STEPS [SEED]]]      # default hybrid:5:lag=2 40 3
//! ```
//!
//! METHOD is any of `bel track --method` (exact, prune:N, hybrid:N[:lag=L], gpb2, imm, rbpf:N).

use bel::dbn::hybrid::HybridSlice;
use bel::dbn::hybrid::run::{Method, track};

fn main() -> bel::Result<()> {
    let mut args = std::env::args().skip(1);
    let method: Method = args.next().as_deref().unwrap_or("hybrid:5:lag=2").parse()?;
    let steps: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(40);
    let seed: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(3);
    let net = bel::dbn::builders::float_switch();
    // The sampled run: hidden state (leak) unread, the meter and the switch read.
    let runs = net.sample(seed, steps)?;
    let slices: Vec<HybridSlice> = runs
        .iter()
        .map(|(d, x)| HybridSlice { discrete: vec![None, Some(d[1])], continuous: vec![None, Some(x[1])] })
        .collect();
    let engine = bel::Engine::from_env()?;
    let approx = track(&net, &method, &engine, seed, &slices)?;
    let exact = track(&net, &Method::Exact, &engine, seed, &slices)?;
    println!("step  leak  P(leak) {:<14} exact     level mean", method.to_string());
    for (t, (d, _)) in runs.iter().enumerate() {
        println!(
            "{t:>4}  {:>4}  {:>22.4}  {:>8.4}  {:>10.3}",
            d[0], approx.marginals[t][0][1], exact.marginals[t][0][1], approx.means[t][0]
        );
    }
    println!(
        "log-likelihood {:.3} (exact {:.3}); {:.3} s (exact {:.3} s)",
        approx.log_likelihood, exact.log_likelihood, approx.seconds, exact.seconds
    );
    Ok(())
}
