//! Phase functions (PVR 9.5, 14.7, `PhaseFunction.cpp`): normalised over the sphere,
//! `cosθ = dot(wi, wo)` with wi pointing from the light to the sample and wo toward the
//! eye, so g > 0 scatters forward toward the eye.

use serde_json::{json, Value as J};

/// 1/(4π) in float, PVR's `k_isotropic`.
pub const K_ISOTROPIC: f32 = (1.0 / (4.0 * std::f64::consts::PI)) as f32;

#[derive(Clone, Debug, PartialEq)]
pub enum Phase {
    Isotropic,
    HenyeyGreenstein {
        g: f32,
    },
    /// `p2·(1 - blend) + p1·blend` (blend clamped to [0, 1]).
    DoubleHenyeyGreenstein {
        g1: f32,
        g2: f32,
        blend: f32,
    },
}

#[inline]
fn hg(g: f32, cos_theta: f32) -> f32 {
    let denom = 1.0 + g * g - 2.0 * g * cos_theta;
    K_ISOTROPIC * (1.0 - g * g) / (denom * denom.sqrt())
}

impl Phase {
    #[inline]
    pub fn eval(&self, cos_theta: f32) -> f32 {
        match *self {
            Phase::Isotropic => K_ISOTROPIC,
            Phase::HenyeyGreenstein { g } => hg(g, cos_theta),
            Phase::DoubleHenyeyGreenstein { g1, g2, blend } => {
                hg(g2, cos_theta) * (1.0 - blend) + hg(g1, cos_theta) * blend
            }
        }
    }

    pub fn name(&self) -> String {
        match self {
            Phase::Isotropic => "Isotropic".into(),
            Phase::HenyeyGreenstein { g } => format!("HenyeyGreenstein {g}"),
            Phase::DoubleHenyeyGreenstein { g1, g2, blend } => format!("DoubleHenyeyGreenstein {g1} {g2} {blend}"),
        }
    }

    pub fn from_json(v: &J) -> Phase {
        match v.get("type").and_then(J::as_str) {
            Some("HenyeyGreenstein") => Phase::HenyeyGreenstein { g: num(v, "g", 0.0).clamp(-1.0, 1.0) },
            Some("DoubleHenyeyGreenstein") => Phase::DoubleHenyeyGreenstein {
                g1: num(v, "g1", 0.0).clamp(-1.0, 1.0),
                g2: num(v, "g2", 0.0).clamp(-1.0, 1.0),
                blend: num(v, "blend", 0.5).clamp(0.0, 1.0),
            },
            _ => Phase::Isotropic,
        }
    }
}

fn num(v: &J, k: &str, d: f64) -> f32 {
    v.get(k).and_then(J::as_f64).unwrap_or(d) as f32
}

/// The `phase` param every volume node declares (default Isotropic).
pub fn phase_param() -> pvr_engine::ParamSpec {
    pvr_engine::ParamSpec::new(
        "phase",
        pvr_engine::ParamKind::Json { validator: validate_phase, schema: "{type, ...}" },
        serde_json::json!({"type": "Isotropic"}),
        "phase function",
    )
}

/// Validator for a volume's `phase` param.
pub fn validate_phase(v: &J) -> Result<J, Vec<(String, String)>> {
    let err = |p: &str, m: &str| Err(vec![(p.to_string(), m.to_string())]);
    let Some(obj) = v.as_object() else {
        return err("", "expected {\"type\": \"Isotropic\" | \"HenyeyGreenstein\", ...}");
    };
    match obj.get("type").and_then(J::as_str) {
        Some("Isotropic") => {
            if let Some(k) = obj.keys().find(|k| *k != "type") {
                return err(&format!(".{k}"), "Isotropic takes no parameters");
            }
            Ok(json!({"type": "Isotropic"}))
        }
        Some("HenyeyGreenstein") => {
            if let Some(k) = obj.keys().find(|k| *k != "type" && *k != "g") {
                return err(&format!(".{k}"), "unknown key (HenyeyGreenstein takes g)");
            }
            match obj.get("g").map(|g| g.as_f64().filter(|g| (-1.0..=1.0).contains(g))) {
                None => Ok(json!({"type": "HenyeyGreenstein", "g": 0.0})),
                Some(Some(g)) => Ok(json!({"type": "HenyeyGreenstein", "g": g})),
                Some(None) => err(".g", "g must be a number in [-1, 1]"),
            }
        }
        Some("DoubleHenyeyGreenstein") => {
            if let Some(k) = obj.keys().find(|k| !["type", "g1", "g2", "blend"].contains(&k.as_str())) {
                return err(&format!(".{k}"), "unknown key (DoubleHenyeyGreenstein takes g1, g2, blend)");
            }
            let mut out = serde_json::Map::new();
            out.insert("type".into(), json!("DoubleHenyeyGreenstein"));
            for (k, lo, hi, d) in [("g1", -1.0, 1.0, 0.0), ("g2", -1.0, 1.0, 0.0), ("blend", 0.0, 1.0, 0.5)] {
                match obj.get(k).map(|x| x.as_f64().filter(|x| (lo..=hi).contains(x))) {
                    None => out.insert(k.into(), json!(d)),
                    Some(Some(x)) => out.insert(k.into(), json!(x)),
                    Some(None) => return err(&format!(".{k}"), &format!("{k} must be a number in [{lo}, {hi}]")),
                };
            }
            Ok(J::Object(out))
        }
        Some(t) => {
            err(".type", &format!("unknown phase function '{t}' (Isotropic, HenyeyGreenstein, DoubleHenyeyGreenstein)"))
        }
        None => err(".type", "missing phase function type"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn integrate(p: &Phase) -> f64 {
        let n = 20000;
        (0..n)
            .map(|i| {
                let mu = -1.0 + 2.0 * (i as f64 + 0.5) / n as f64;
                p.eval(mu as f32) as f64 * 2.0 * std::f64::consts::PI * (2.0 / n as f64)
            })
            .sum()
    }

    #[test]
    fn phase_functions_integrate_to_one() {
        assert!((integrate(&Phase::Isotropic) - 1.0).abs() < 1e-3);
        assert!((integrate(&Phase::HenyeyGreenstein { g: 0.6 }) - 1.0).abs() < 1e-3);
        assert!((integrate(&Phase::DoubleHenyeyGreenstein { g1: 0.8, g2: -0.3, blend: 0.4 }) - 1.0).abs() < 1e-3);
    }

    #[test]
    fn henyey_greenstein_mean_cosine_is_g() {
        let n = 200000;
        let p = Phase::HenyeyGreenstein { g: 0.7 };
        let mean: f64 = (0..n)
            .map(|i| {
                let mu = -1.0 + 2.0 * (i as f64 + 0.5) / n as f64;
                mu * p.eval(mu as f32) as f64 * 2.0 * std::f64::consts::PI * (2.0 / n as f64)
            })
            .sum();
        assert!((mean - 0.7).abs() < 0.01, "{mean}");
    }
}
