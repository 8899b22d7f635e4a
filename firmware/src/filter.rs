//! Anti-alias low-pass and decimation: a Kaiser-windowed-sinc FIR, evaluated only at the output
//! instants.
//!
//! Dropping samples (keeping every M-th) folds everything above the output Nyquist frequency back
//! into the band; here every input sample goes through the FIR, and the FIR is evaluated once per
//! M inputs (the compute-on-output form of a polyphase decimator: same arithmetic, no wasted
//! outputs). Coefficients are designed at run time from the input rate, cut-off and tap count,
//! normalised to unity DC gain. The filter is linear phase with a group delay of (TAPS − 1) / 2
//! input samples; [`Decimator::group_delay_s`] gives it for time alignment, and the filter kind,
//! cut-off and rates go into the run metadata.
//!
//! The window is Kaiser with β for [`DEFAULT_STOPBAND_DB`] (60 dB) by default. Its transition
//! band is about `(A − 8) / (2.285 · 2π · (TAPS − 1)) · f_in` wide, centred on the cut-off (-6 dB
//! point): with 64 taps, 5.7 % of the input rate. Pick the cut-off so that the cut-off plus half
//! of that lies below the output Nyquist frequency.

/// Channels filtered in parallel.
pub const MAX_CHANNELS: usize = 4;
/// Default tap count.
pub const DEFAULT_TAPS: usize = 64;
/// Stop-band attenuation the default Kaiser β is chosen for, dB.
pub const DEFAULT_STOPBAND_DB: f32 = 60.0;
/// Filter-kind code of this filter in the run metadata (1 = windowed-sinc FIR).
pub const FILTER_KIND: u8 = 1;

/// Why a filter could not be designed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FilterError {
    /// Input rate not finite and positive.
    BadRate,
    /// Cut-off not finite and positive.
    BadCutoff,
    /// Cut-off at or above the output Nyquist frequency: the output would alias.
    CutoffAboveOutputNyquist,
    /// Decimation factor zero.
    BadDecimation,
    /// Zero taps.
    NoTaps,
    /// Kaiser β negative or not finite.
    BadBeta,
}

/// Kaiser β for a stop-band attenuation of `atten_db` (Kaiser's empirical formula).
pub fn kaiser_beta(atten_db: f32) -> f32 {
    let a = atten_db as f64;
    let b = if a > 50.0 {
        0.1102 * (a - 8.7)
    } else if a >= 21.0 {
        0.5842 * libm::pow(a - 21.0, 0.4) + 0.07886 * (a - 21.0)
    } else {
        0.0
    };
    b as f32
}

/// Modified Bessel function of the first kind, order 0 (power series; converges for all x).
fn bessel_i0(x: f64) -> f64 {
    let q = x * x / 4.0;
    let mut term = 1.0;
    let mut sum = 1.0;
    let mut k = 1.0;
    while term > 1e-12 * sum {
        term *= q / (k * k);
        sum += term;
        k += 1.0;
    }
    sum
}

/// Designs a Kaiser-windowed-sinc low-pass into `h`, normalised to unity DC gain.
///
/// `cutoff_norm` is the cut-off as a fraction of the sample rate (0 < f < 0.5).
pub fn design_lowpass(h: &mut [f32], cutoff_norm: f64, beta: f64) {
    let n = h.len();
    if n == 0 {
        return;
    }
    let centre = (n as f64 - 1.0) / 2.0;
    let i0_beta = bessel_i0(beta);
    let mut sum = 0.0f64;
    for (i, hi) in h.iter_mut().enumerate() {
        let t = i as f64 - centre;
        let x = 2.0 * cutoff_norm * t;
        let sinc = if x == 0.0 {
            1.0
        } else {
            libm::sin(core::f64::consts::PI * x) / (core::f64::consts::PI * x)
        };
        let w = if n == 1 {
            1.0
        } else {
            let r = t / centre;
            bessel_i0(beta * libm::sqrt((1.0 - r * r).max(0.0))) / i0_beta
        };
        let v = 2.0 * cutoff_norm * sinc * w;
        sum += v;
        *hi = v as f32;
    }
    if sum != 0.0 {
        for hi in h.iter_mut() {
            *hi = (*hi as f64 / sum) as f32;
        }
    }
}

/// FIR low-pass and decimator for up to [`MAX_CHANNELS`] channels; no allocation.
#[derive(Clone, Debug)]
pub struct Decimator<const TAPS: usize = DEFAULT_TAPS> {
    /// Coefficients in reverse order, so that `rev[j]` multiplies the j-th oldest sample.
    rev: [f32; TAPS],
    hist: [[f32; TAPS]; MAX_CHANNELS],
    /// Next write position = index of the oldest sample.
    pos: usize,
    phase: usize,
    m: usize,
    input_rate_hz: f32,
    cutoff_hz: f32,
}

impl<const TAPS: usize> Decimator<TAPS> {
    /// Designs the filter for `input_rate_hz`, a −6 dB cut-off `cutoff_hz` and decimation `m`,
    /// with the Kaiser β of [`DEFAULT_STOPBAND_DB`].
    pub fn new(input_rate_hz: f32, cutoff_hz: f32, m: usize) -> Result<Self, FilterError> {
        Self::with_kaiser_beta(input_rate_hz, cutoff_hz, m, kaiser_beta(DEFAULT_STOPBAND_DB))
    }

    /// As [`new`](Self::new) with an explicit Kaiser β (0 = rectangular window; see
    /// [`kaiser_beta`]).
    pub fn with_kaiser_beta(input_rate_hz: f32, cutoff_hz: f32, m: usize, beta: f32) -> Result<Self, FilterError> {
        if TAPS == 0 {
            return Err(FilterError::NoTaps);
        }
        if !(input_rate_hz.is_finite() && input_rate_hz > 0.0) {
            return Err(FilterError::BadRate);
        }
        if m == 0 {
            return Err(FilterError::BadDecimation);
        }
        if !(cutoff_hz.is_finite() && cutoff_hz > 0.0) {
            return Err(FilterError::BadCutoff);
        }
        if cutoff_hz >= input_rate_hz / (2.0 * m as f32) {
            return Err(FilterError::CutoffAboveOutputNyquist);
        }
        if !(beta.is_finite() && beta >= 0.0) {
            return Err(FilterError::BadBeta);
        }
        let mut h = [0.0f32; TAPS];
        design_lowpass(&mut h, f64::from(cutoff_hz) / f64::from(input_rate_hz), f64::from(beta));
        let mut rev = [0.0f32; TAPS];
        for (r, c) in rev.iter_mut().zip(h.iter().rev()) {
            *r = *c;
        }
        Ok(Decimator {
            rev,
            hist: [[0.0; TAPS]; MAX_CHANNELS],
            pos: 0,
            phase: 0,
            m,
            input_rate_hz,
            cutoff_hz,
        })
    }

    /// Feeds one input sample of every channel; returns an output sample every `m` inputs.
    pub fn push(&mut self, x: [f32; MAX_CHANNELS]) -> Option<[f32; MAX_CHANNELS]> {
        for (h, v) in self.hist.iter_mut().zip(x) {
            h[self.pos] = v;
        }
        self.pos = if self.pos + 1 == TAPS { 0 } else { self.pos + 1 };
        self.phase += 1;
        if self.phase < self.m {
            return None;
        }
        self.phase = 0;
        let mut y = [0.0f32; MAX_CHANNELS];
        let split = TAPS - self.pos;
        for (yc, h) in y.iter_mut().zip(self.hist.iter()) {
            // Oldest samples are h[pos..], then the newer h[..pos].
            let older: f32 = self.rev[..split].iter().zip(&h[self.pos..]).map(|(c, s)| c * s).sum();
            let newer: f32 = self.rev[split..].iter().zip(&h[..self.pos]).map(|(c, s)| c * s).sum();
            *yc = older + newer;
        }
        Some(y)
    }

    /// Clears the history and the decimation phase.
    pub fn reset(&mut self) {
        self.hist = [[0.0; TAPS]; MAX_CHANNELS];
        self.pos = 0;
        self.phase = 0;
    }

    /// Fills the history with `x`, so that a steady input gives a steady output at once (no
    /// start-up transient from the zero history).
    pub fn prime(&mut self, x: [f32; MAX_CHANNELS]) {
        for (h, v) in self.hist.iter_mut().zip(x) {
            h.fill(v);
        }
    }

    /// Coefficients h[0..TAPS] (symmetric, summing to 1).
    pub fn coefficients(&self) -> [f32; TAPS] {
        let mut h = [0.0f32; TAPS];
        for (c, r) in h.iter_mut().zip(self.rev.iter().rev()) {
            *c = *r;
        }
        h
    }

    /// Magnitude of the designed frequency response at `f_hz` (linear, 1 at DC).
    pub fn response(&self, f_hz: f32) -> f32 {
        let w = 2.0 * core::f64::consts::PI * f64::from(f_hz) / f64::from(self.input_rate_hz);
        let (mut re, mut im) = (0.0f64, 0.0f64);
        for (k, c) in self.rev.iter().rev().enumerate() {
            re += f64::from(*c) * libm::cos(w * k as f64);
            im -= f64::from(*c) * libm::sin(w * k as f64);
        }
        libm::sqrt(re * re + im * im) as f32
    }

    /// Decimation factor.
    pub fn decimation(&self) -> usize {
        self.m
    }

    /// Input (ADC) rate, Hz.
    pub fn input_rate_hz(&self) -> f32 {
        self.input_rate_hz
    }

    /// Output rate, Hz.
    pub fn output_rate_hz(&self) -> f32 {
        self.input_rate_hz / self.m as f32
    }

    /// Design cut-off (−6 dB), Hz.
    pub fn cutoff_hz(&self) -> f32 {
        self.cutoff_hz
    }

    /// Group delay, input samples.
    pub fn group_delay_samples(&self) -> f32 {
        (TAPS as f32 - 1.0) / 2.0
    }

    /// Group delay, s: an output sample describes the input this long before it was produced.
    pub fn group_delay_s(&self) -> f32 {
        self.group_delay_samples() / self.input_rate_hz
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FS: f32 = 1000.0;
    const M: usize = 4; // output 250 Hz, Nyquist 125 Hz
    const FC: f32 = 100.0;

    fn tone(f: f32, n: usize) -> f32 {
        libm::sinf(2.0 * core::f32::consts::PI * f * n as f32 / FS)
    }

    /// Amplitude of the component at `f` in `y` sampled at `rate` (least-squares projection over
    /// a whole number of cycles).
    fn amplitude(y: &[f32], f: f32, rate: f32) -> f32 {
        let (mut s, mut c) = (0.0f64, 0.0f64);
        for (k, v) in y.iter().enumerate() {
            let ph = 2.0 * core::f64::consts::PI * f as f64 * k as f64 / rate as f64;
            s += *v as f64 * libm::sin(ph);
            c += *v as f64 * libm::cos(ph);
        }
        let n = y.len() as f64;
        (2.0 * libm::sqrt(s * s + c * c) / n) as f32
    }

    fn db(x: f32) -> f32 {
        20.0 * libm::log10f(x)
    }

    /// Runs `n_in` inputs of per-channel signals, returns outputs of channel `ch` after warm-up.
    fn run(ch_signals: [fn(usize) -> f32; 4], n_in: usize, out: &mut [[f32; 4]]) -> usize {
        let mut d = Decimator::<64>::new(FS, FC, M).unwrap();
        let mut k = 0;
        for n in 0..n_in {
            let x = [ch_signals[0](n), ch_signals[1](n), ch_signals[2](n), ch_signals[3](n)];
            if let Some(y) = d.push(x) {
                if k < out.len() {
                    out[k] = y;
                }
                k += 1;
            }
        }
        k
    }

    #[test]
    fn unity_dc_gain_on_every_channel() {
        let d = Decimator::<64>::new(FS, FC, M).unwrap();
        let sum: f32 = d.coefficients().iter().sum();
        assert!((sum - 1.0).abs() < 1e-6);
        let mut out = [[0.0; 4]; 100];
        run([|_| 1.0, |_| -2.5, |_| 0.125, |_| 1000.0], 400, &mut out);
        // After the 64-tap history has filled (16 outputs), the output equals the input.
        for y in &out[16..] {
            assert!((y[0] - 1.0).abs() < 1e-5, "{y:?}");
            assert!((y[1] + 2.5).abs() < 1e-5);
            assert!((y[2] - 0.125).abs() < 1e-6);
            assert!((y[3] - 1000.0).abs() < 1e-2);
        }
    }

    #[test]
    fn passband_tone_passes_and_stopband_tone_is_rejected() {
        // Channel 0: 50 Hz (passband); channel 1: 130 Hz, 5 Hz above the 125 Hz output Nyquist,
        // whose alias would land at 250 − 130 = 120 Hz; channels 2, 3 idle.
        let mut out = [[0.0; 4]; 1100];
        let n = run(
            [|n| tone(50.0, n), |n| tone(130.0, n), |_| 0.0, |_| 0.0],
            4400,
            &mut out,
        );
        assert_eq!(n, 1100);
        // Steady state: skip the first 100 outputs; 1000 outputs = 200 cycles of 50 Hz and
        // 480 cycles of 120 Hz at 250 Hz.
        let ch0: [f32; 1000] = core::array::from_fn(|k| out[100 + k][0]);
        let ch1: [f32; 1000] = core::array::from_fn(|k| out[100 + k][1]);
        let g_pass = db(amplitude(&ch0, 50.0, 250.0));
        assert!(g_pass.abs() < 0.1, "passband gain {g_pass} dB");
        let d = Decimator::<64>::new(FS, FC, M).unwrap();
        assert!((g_pass - db(d.response(50.0))).abs() < 0.01);
        let g_alias = db(amplitude(&ch1, 120.0, 250.0));
        assert!(g_alias < -40.0, "130 Hz tone leaks at {g_alias} dB");
        // And the whole channel-1 output is that small (RMS of a unit sine is 0.707).
        let rms = libm::sqrtf(ch1.iter().map(|v| v * v).sum::<f32>() / 1000.0);
        assert!(db(rms / core::f32::consts::FRAC_1_SQRT_2) < -40.0);
    }

    #[test]
    fn plain_sample_dropping_aliases_the_same_tone() {
        // Keeping every 4th sample of the 130 Hz tone gives a full-amplitude 120 Hz tone.
        let dropped: [f32; 1000] = core::array::from_fn(|k| tone(130.0, k * M));
        let g = db(amplitude(&dropped, 120.0, 250.0));
        assert!(g.abs() < 0.1, "alias at {g} dB");
    }

    #[test]
    fn output_count_is_input_over_m() {
        let mut out = [[0.0; 4]; 1];
        assert_eq!(run([|_| 0.0; 4], 1000, &mut out), 250);
        assert_eq!(run([|_| 0.0; 4], 1003, &mut out), 250);
        let mut d = Decimator::<16>::new(FS, 40.0, 10).unwrap();
        let outs = (0..1000).filter_map(|_| d.push([0.0; 4])).count();
        assert_eq!(outs, 100);
    }

    #[test]
    fn impulse_response_is_the_coefficients() {
        // With M = 1 the output is the plain convolution: an impulse reads out h.
        let mut d = Decimator::<32>::new(FS, 200.0, 1).unwrap();
        let h = d.coefficients();
        for (n, hn) in h.iter().enumerate() {
            let y = d.push([if n == 0 { 1.0 } else { 0.0 }; 4]).unwrap();
            assert!((y[0] - hn).abs() < 1e-7);
        }
        // Symmetric (linear phase).
        for k in 0..16 {
            assert!((h[k] - h[31 - k]).abs() < 1e-7);
        }
        assert_eq!(d.group_delay_samples(), 15.5);
    }

    #[test]
    fn prime_removes_the_start_up_transient() {
        let mut d = Decimator::<64>::new(FS, FC, M).unwrap();
        d.prime([3.0; 4]);
        let y = (0..4).find_map(|_| d.push([3.0; 4])).unwrap();
        assert!((y[0] - 3.0).abs() < 1e-5);
    }

    #[test]
    fn rejects_configurations_that_alias_or_make_no_sense() {
        assert_eq!(
            Decimator::<64>::new(FS, 125.0, 4).unwrap_err(),
            FilterError::CutoffAboveOutputNyquist
        );
        assert_eq!(
            Decimator::<64>::new(FS, 10.0, 0).unwrap_err(),
            FilterError::BadDecimation
        );
        assert_eq!(
            Decimator::<64>::new(f32::NAN, 10.0, 4).unwrap_err(),
            FilterError::BadRate
        );
        assert_eq!(Decimator::<64>::new(FS, -1.0, 4).unwrap_err(), FilterError::BadCutoff);
        assert_eq!(Decimator::<0>::new(FS, 10.0, 4).unwrap_err(), FilterError::NoTaps);
    }

    #[test]
    fn kaiser_beta_matches_the_formula_table() {
        // Kaiser: β = 0.1102 (A − 8.7) above 50 dB → 5.653 at 60 dB; 0 below 21 dB.
        assert!((kaiser_beta(60.0) - 5.653).abs() < 1e-3);
        assert_eq!(kaiser_beta(20.0), 0.0);
        // I0(0) = 1; I0(1) = 1.2660658777 (tables).
        assert!((bessel_i0(0.0) - 1.0).abs() < 1e-15);
        assert!((bessel_i0(1.0) - 1.266_065_877_752_008).abs() < 1e-10);
    }
}
