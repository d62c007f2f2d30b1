//! [`StepLanes`]: the [`StepAccumulator`]s of a lock-step batch's lanes as
//! one structure of arrays, so that a sample of every lane folds in with the
//! vector unit's arithmetic. Only the common sample takes that path: one
//! after the first at or after t0, finite, crossing no rise threshold and
//! no band edge. Any other (once or a few times a rollout) takes the lane
//! out, pushes it through [`StepAccumulator::push`] and puts it back, so
//! that every lane is bit for bit the accumulator fed alone.

use quadtune_sim::{Lanes, Mask};

use super::{BAND, RISE_HI, RISE_LO, Sample, StepAccumulator, StepSpec};

/// A [`StepAccumulator`] per lane, field by field. An `Option` of the
/// accumulator is a value lane and a mask of the lanes that have one.
#[derive(Debug, Clone)]
pub struct StepLanes<const L: usize> {
    spec: StepSpec,
    amp: f64,
    window_end: Option<f64>,
    latest_t: (Lanes<L>, Mask<L>),
    prev: SampleLanes<L>,
    has_prev: Mask<L>,
    t_lo: (Lanes<L>, Mask<L>),
    t_hi: (Lanes<L>, Mask<L>),
    max_s: Lanes<L>,
    max_d: Lanes<L>,
    peak: Lanes<L>,
    peak_t: Lanes<L>,
    settle_t: (Lanes<L>, Mask<L>),
    itae: Lanes<L>,
    iae: Lanes<L>,
    ise: Lanes<L>,
    effort: Lanes<L>,
    diverged_at: (Lanes<L>, Mask<L>),
    /// The lanes with a latest time and a previous sample, not diverged:
    /// those whose next sample may be a common one.
    steady: Mask<L>,
}

/// [`Sample`] per lane.
#[derive(Debug, Clone, Copy)]
struct SampleLanes<const L: usize> {
    t: Lanes<L>,
    u: Lanes<L>,
    s: Lanes<L>,
    d: Lanes<L>,
    e: Lanes<L>,
}

impl<const L: usize> StepLanes<L> {
    /// Every lane `acc`.
    pub fn splat(acc: &StepAccumulator) -> Self {
        let mut lanes = Self {
            spec: acc.spec,
            amp: acc.amp,
            window_end: acc.window_end,
            latest_t: none(),
            prev: SampleLanes {
                t: Lanes::splat(0.0),
                u: Lanes::splat(0.0),
                s: Lanes::splat(0.0),
                d: Lanes::splat(0.0),
                e: Lanes::splat(0.0),
            },
            has_prev: [false; L],
            t_lo: none(),
            t_hi: none(),
            max_s: Lanes::splat(0.0),
            max_d: Lanes::splat(0.0),
            peak: Lanes::splat(0.0),
            peak_t: Lanes::splat(0.0),
            settle_t: none(),
            itae: Lanes::splat(0.0),
            iae: Lanes::splat(0.0),
            ise: Lanes::splat(0.0),
            effort: Lanes::splat(0.0),
            diverged_at: none(),
            steady: [false; L],
        };
        for l in 0..L {
            lanes.set_lane(l, acc);
        }
        lanes
    }

    /// Lane `l`'s accumulator.
    pub fn lane(&self, l: usize) -> StepAccumulator {
        let p = &self.prev;
        StepAccumulator {
            spec: self.spec,
            amp: self.amp,
            window_end: self.window_end,
            latest_t: get(&self.latest_t, l),
            prev: self.has_prev[l].then(|| Sample {
                t: p.t.0[l],
                u: p.u.0[l],
                s: p.s.0[l],
                d: p.d.0[l],
                e: p.e.0[l],
            }),
            t_lo: get(&self.t_lo, l),
            t_hi: get(&self.t_hi, l),
            max_s: self.max_s.0[l],
            max_d: self.max_d.0[l],
            peak: self.peak.0[l],
            peak_t: self.peak_t.0[l],
            settle_t: get(&self.settle_t, l),
            itae: self.itae.0[l],
            iae: self.iae.0[l],
            ise: self.ise.0[l],
            effort: self.effort.0[l],
            diverged_at: get(&self.diverged_at, l),
        }
    }

    /// Lane `l` becomes `acc` (which measures this batch's step).
    fn set_lane(&mut self, l: usize, acc: &StepAccumulator) {
        set(&mut self.latest_t, l, acc.latest_t);
        self.has_prev[l] = acc.prev.is_some();
        if let Some(p) = acc.prev {
            let q = &mut self.prev;
            (q.t.0[l], q.u.0[l], q.s.0[l], q.d.0[l], q.e.0[l]) = (p.t, p.u, p.s, p.d, p.e);
        }
        set(&mut self.t_lo, l, acc.t_lo);
        set(&mut self.t_hi, l, acc.t_hi);
        self.max_s.0[l] = acc.max_s;
        self.max_d.0[l] = acc.max_d;
        self.peak.0[l] = acc.peak;
        self.peak_t.0[l] = acc.peak_t;
        set(&mut self.settle_t, l, acc.settle_t);
        self.itae.0[l] = acc.itae;
        self.iae.0[l] = acc.iae;
        self.ise.0[l] = acc.ise;
        self.effort.0[l] = acc.effort;
        set(&mut self.diverged_at, l, acc.diverged_at);
        self.steady[l] = acc.latest_t.is_some() && acc.prev.is_some() && acc.diverged_at.is_none();
    }

    /// Lane i is lane `from[i]` of `self`.
    pub fn gathered<const M: usize>(&self, from: &[usize; M]) -> StepLanes<M> {
        let mut out = StepLanes::<M>::splat(&self.lane(from[0]));
        for (i, &l) in from.iter().enumerate().skip(1) {
            out.set_lane(i, &self.lane(l));
        }
        out
    }

    /// [`StepAccumulator::push`] of `(t, y[l], u[l])` to each lane `l` still
    /// `flying`.
    #[inline(always)]
    pub fn push(&mut self, t: f64, y: &Lanes<L>, u: &Lanes<L>, flying: &Mask<L>) {
        let t0 = self.spec.t0;
        let (y, u) = (*y, *u);
        let finite_in = y.test(u, |y, u| y.is_finite() & u.is_finite());
        if !t.is_finite() || t < t0 {
            // Before t0 a finite sample only moves the latest time; a
            // non-finite time or sample is pushed alone.
            let odd: Mask<L> = std::array::from_fn(|l| {
                flying[l] & (!t.is_finite() | (!self.diverged_at.1[l] & !finite_in[l]))
            });
            if t.is_finite() {
                for l in (0..L).filter(|&l| flying[l] & !odd[l]) {
                    let latest = &mut self.latest_t;
                    latest.0.0[l] = if latest.1[l] { latest.0.0[l].max(t) } else { t };
                    latest.1[l] = true;
                }
            }
            self.push_odd(t, &y, &u, &odd);
            return;
        }
        let (spec, amp) = (self.spec, self.amp);
        let s = (y - spec.y0) / amp;
        let d = (y - spec.r) / amp;
        let e = (spec.r - y).abs();
        let dev = (y - spec.y0).abs();
        let p = self.prev;
        let dt = t - p.t;
        let ep = p.e;
        let itae = self.itae + 0.5 * dt * ((p.t - t0) * ep + (t - t0) * e);
        let iae = self.iae + 0.5 * dt * (ep + e);
        let ise = self.ise + 0.5 * dt * (ep * ep + e * e);
        let effort = self.effort + p.u * p.u * dt;
        let since = t - t0;
        // NaN in a lane where any value the scalar code checks is not
        // finite (or their sum overflows: that lane is pushed alone).
        let probe = (s + d + itae + iae + ise + effort + dev + e + y + u) * 0.0;
        let outside_before = p.d.abs().test(Lanes::splat(BAND), |a, b| a > b);
        let inside_now = d.abs().test(Lanes::splat(BAND), |a, b| a <= b);
        let past_lo = s.test(Lanes::splat(RISE_LO), |a, b| a >= b);
        let past_hi = s.test(Lanes::splat(RISE_HI), |a, b| a >= b);
        let (mut common, mut odd) = ([false; L], [false; L]);
        for l in 0..L {
            let crosses = (!self.t_lo.1[l] & past_lo[l])
                | (!self.t_hi.1[l] & past_hi[l])
                | (outside_before[l] & inside_now[l]);
            common[l] = flying[l]
                & self.steady[l]
                & (probe.0[l] == 0.0)
                & (t >= p.t.0[l])
                & since.is_finite()
                & !crosses;
            odd[l] = flying[l] & !common[l];
        }
        let keep = |new: Lanes<L>, old: Lanes<L>| Lanes::select(common, new, old);
        self.latest_t.0 = keep(self.latest_t.0.max(Lanes::splat(t)), self.latest_t.0);
        self.itae = keep(itae, self.itae);
        self.iae = keep(iae, self.iae);
        self.ise = keep(ise, self.ise);
        self.effort = keep(effort, self.effort);
        self.max_s = keep(self.max_s.max(s), self.max_s);
        self.max_d = keep(self.max_d.max(d), self.max_d);
        let higher = std::array::from_fn(|l| common[l] & (dev.0[l] > self.peak.0[l]));
        self.peak = Lanes::select(higher, dev, self.peak);
        self.peak_t = Lanes::select(higher, Lanes::splat(since), self.peak_t);
        self.prev = SampleLanes {
            t: keep(Lanes::splat(t), p.t),
            u: keep(u, p.u),
            s: keep(s, p.s),
            d: keep(d, p.d),
            e: keep(e, p.e),
        };
        if odd.contains(&true) {
            self.push_odd(t, &y, &u, &odd);
        }
    }

    /// Pushes the sample of each `odd` lane through its accumulator alone.
    #[inline(never)]
    fn push_odd(&mut self, t: f64, y: &Lanes<L>, u: &Lanes<L>, odd: &Mask<L>) {
        for l in (0..L).filter(|&l| odd[l]) {
            let mut acc = self.lane(l);
            acc.push(t, y.0[l], u.0[l]);
            self.set_lane(l, &acc);
        }
    }
}

fn none<const L: usize>() -> (Lanes<L>, Mask<L>) {
    (Lanes::splat(0.0), [false; L])
}

fn get<const L: usize>(v: &(Lanes<L>, Mask<L>), l: usize) -> Option<f64> {
    v.1[l].then_some(v.0.0[l])
}

fn set<const L: usize>(v: &mut (Lanes<L>, Mask<L>), l: usize, x: Option<f64>) {
    v.1[l] = x.is_some();
    v.0.0[l] = x.unwrap_or(0.0);
}
