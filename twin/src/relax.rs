//! First-order relaxation over one period, exact for a target held over it: the lid of the
//! continuum tier and every lagged channel of the surrogate move this way, and the
//! surrogate's fit evaluates its step responses with the same arithmetic as its engine.

/// A first-order lag of time constant `tau` over periods of `dt`, its factors computed once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Lag {
    /// `exp(-dt / tau)`: what is left of the distance to the target at the period's end.
    decay: f64,
    /// `(1 - exp(-dt / tau)) / (dt / tau)`: what is left of it on average over the period.
    mean_decay: f64,
}

impl Lag {
    /// The lag of time constant `tau_s` (0 or less: none, the value is the target at once)
    /// over periods of `dt_s`.
    pub fn new(dt_s: f64, tau_s: f64) -> Lag {
        if tau_s <= 0.0 {
            return Lag {
                decay: 0.0,
                mean_decay: 0.0,
            };
        }
        let x = dt_s / tau_s;
        Lag {
            decay: (-x).exp(),
            // Without cancellation for a long time constant.
            mean_decay: if x < 1e-12 { 1.0 } else { -(-x).exp_m1() / x },
        }
    }

    /// `value` relaxing toward `target` for one period: its value at the end of the period
    /// and its mean over the period.
    pub fn step(&self, value: f64, target: f64) -> (f64, f64) {
        let gap = value - target;
        (target + gap * self.decay, target + gap * self.mean_decay)
    }
}

#[cfg(test)]
mod tests {
    use super::Lag;

    #[test]
    fn relaxation_is_exact_over_any_split_of_the_time() {
        let (once, mean) = Lag::new(0.3, 0.1).step(1.0, 0.0);
        assert!((once - (-3.0f64).exp()).abs() < 1e-15);
        assert!((mean - (1.0 - (-3.0f64).exp()) / 3.0).abs() < 1e-15);
        let third = Lag::new(0.1, 0.1);
        let mut x = 1.0;
        for _ in 0..3 {
            x = third.step(x, 0.0).0;
        }
        assert!((x - once).abs() < 1e-15);
        assert_eq!(Lag::new(0.1, 0.0).step(2.0, 5.0), (5.0, 5.0));
        assert_eq!(
            third.step(5.0, 5.0),
            (5.0, 5.0),
            "at the target it stays exactly"
        );
    }
}
