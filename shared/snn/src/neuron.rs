//! Current-based LIF with exponential synapses (PyNN `IF_curr_exp`), advanced per
//! 1 ms tick exactly the way sPyNNaker does it (docs/model.md#neurons-synapses-and-plasticity).

/// PyNN `IF_curr_exp` parameters (ms, nF, mV, nA).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LifParams {
    pub cm: f64,
    pub tau_m: f64,
    pub tau_refrac: f64,
    pub tau_syn_e: f64,
    pub tau_syn_i: f64,
    pub v_rest: f64,
    pub v_reset: f64,
    pub v_thresh: f64,
    pub i_offset: f64,
}

impl LifParams {
    /// docs/model.md#neurons-synapses-and-plasticity "STD".
    pub const STD: LifParams = LifParams {
        cm: 0.27,
        tau_m: 3.0,
        tau_refrac: 1.0,
        tau_syn_e: 0.3,
        tau_syn_i: 0.3,
        v_rest: -60.0,
        v_reset: -60.0,
        v_thresh: -57.0,
        i_offset: 0.0,
    };
    /// docs/model.md#neurons-synapses-and-plasticity "OUT".
    pub const OUT: LifParams = LifParams {
        v_thresh: -57.5,
        ..LifParams::STD
    };
    /// docs/model.md#neurons-synapses-and-plasticity "GATE" (sPyBlocks gates: fire on one weight-1 input, no refractory period).
    pub const GATE: LifParams = LifParams {
        cm: 0.1,
        tau_m: 0.1,
        tau_refrac: 0.0,
        tau_syn_e: 0.1,
        tau_syn_i: 0.1,
        v_rest: -65.0,
        v_reset: -65.0,
        v_thresh: -64.91,
        i_offset: 0.0,
    };

    pub(crate) fn validate(&self) -> Result<(), String> {
        let pos = [
            ("cm", self.cm),
            ("tau_m", self.tau_m),
            ("tau_syn_e", self.tau_syn_e),
            ("tau_syn_i", self.tau_syn_i),
        ];
        for (n, x) in pos {
            if !(x.is_finite() && x > 0.0) {
                return Err(format!("{n} = {x} must be finite and > 0"));
            }
        }
        let fin = [
            ("tau_refrac", self.tau_refrac),
            ("v_rest", self.v_rest),
            ("v_reset", self.v_reset),
            ("v_thresh", self.v_thresh),
            ("i_offset", self.i_offset),
        ];
        for (n, x) in fin {
            if !x.is_finite() {
                return Err(format!("{n} = {x} must be finite"));
            }
        }
        if self.tau_refrac < 0.0 {
            return Err(format!("tau_refrac = {} must be >= 0", self.tau_refrac));
        }
        if self.v_reset >= self.v_thresh {
            return Err(format!(
                "v_reset = {} must be below v_thresh = {}",
                self.v_reset, self.v_thresh
            ));
        }
        Ok(())
    }
}

/// Per-tick constants derived from [`LifParams`] for dt = 1 ms.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Consts {
    pub dec_e: f64,
    pub dec_i: f64,
    pub init_e: f64,
    pub init_i: f64,
    pub r: f64,
    pub exp_m: f64,
    pub v_rest: f64,
    pub v_reset: f64,
    pub v_thresh: f64,
    pub i_offset: f64,
    pub t_refrac: u32,
}

/// Below this a neuron's distance from rest is snapped to zero so that it can go
/// idle (event-driven update). Threshold margins in the models are >= 5e-3 mV.
pub(crate) const IDLE_EPS: f64 = 1e-10;

impl Consts {
    pub fn new(p: &LifParams) -> Consts {
        let dt = 1.0;
        let dec_e = (-dt / p.tau_syn_e).exp();
        let dec_i = (-dt / p.tau_syn_i).exp();
        // refractory period in whole ticks (sPyNNaker: tau_refrac / timestep)
        let t_refrac = ((p.tau_refrac / dt) - 1e-9).ceil().max(0.0) as u32;
        Consts {
            dec_e,
            dec_i,
            init_e: p.tau_syn_e / dt * (1.0 - dec_e),
            init_i: p.tau_syn_i / dt * (1.0 - dec_i),
            r: p.tau_m / p.cm,
            exp_m: (-dt / p.tau_m).exp(),
            v_rest: p.v_rest,
            v_reset: p.v_reset,
            v_thresh: p.v_thresh,
            i_offset: p.i_offset,
            t_refrac,
        }
    }

    /// One tick of one neuron. `input` is the summed weight arriving this tick
    /// (excitatory, inhibitory magnitudes). Returns (spiked, still_active).
    #[inline(always)]
    pub fn tick(
        &self,
        v: &mut f64,
        ie: &mut f64,
        ii: &mut f64,
        refr: &mut u32,
        input: [f64; 2],
    ) -> (bool, bool) {
        // arriving weights join the (already decayed) synaptic currents
        let e = *ie + input[0] * self.init_e;
        let i = *ii + input[1] * self.init_i;
        let mut spiked = false;
        if *refr > 0 {
            // no integration while refractory
            *refr -= 1;
        } else {
            let alpha = (e - i + self.i_offset) * self.r + self.v_rest;
            let nv = alpha - self.exp_m * (alpha - *v);
            if nv >= self.v_thresh {
                spiked = true;
                *v = self.v_reset;
                *refr = self.t_refrac;
            } else {
                *v = nv;
            }
        }
        // shape the input for the next tick
        let e = e * self.dec_e;
        let i = i * self.dec_i;
        let active = *refr > 0
            || e.abs() > IDLE_EPS
            || i.abs() > IDLE_EPS
            || (*v - self.v_rest).abs() > IDLE_EPS
            || self.i_offset != 0.0;
        if active {
            *ie = e;
            *ii = i;
        } else {
            // close enough to rest: snap to it exactly so the neuron can go idle
            // (and never decays into denormals)
            *ie = 0.0;
            *ii = 0.0;
            *v = self.v_rest;
        }
        (spiked, active)
    }
}
