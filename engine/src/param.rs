//! Parameter declarations, validation and normalisation.
//!
//! A node declares each parameter once ([`ParamSpec`]): name, kind (with range), default
//! and a one-line doc. Validation turns the JSON in a graph file into a normalised value
//! (ints for floats become floats, `0`/`1` flags become booleans, a grey number becomes a
//! colour, defaults are filled in), so that writing a parameter equal to its default, or
//! spelling `1` as `1.0`, changes no key.

use std::path::{Path, PathBuf};

use serde_json::{json, Map, Value as J};

/// Custom validator for structured params: returns the normalised value, or a list of
/// (sub-path, message) problems.
pub type JsonValidator = fn(&J) -> Result<J, Vec<(String, String)>>;

#[derive(Clone)]
pub enum ParamKind {
    Bool,
    Int {
        min: i64,
        max: i64,
    },
    Float {
        min: f64,
        max: f64,
    },
    Vec3,
    /// `[r, g, b]` or one number for grey.
    Color,
    /// An int (applied to every axis) or `[x, y, z]`, each in range.
    IntOrVec3 {
        min: i64,
        max: i64,
    },
    /// `[x, y]` of ints, each in range.
    Int2 {
        min: i64,
        max: i64,
    },
    Str,
    Enum(&'static [&'static str]),
    /// A file the node reads: must exist; keyed by content, not path.
    InputPath,
    /// A file the node writes: its folder must be writable.
    OutputPath,
    /// A value that may vary over the shutter: a constant of the inner kind or
    /// `{"curve": [[t, value], ...]}` with t in [0, 1].
    Animated(Box<ParamKind>),
    /// Free-form JSON checked by a node-specific validator.
    Json {
        validator: JsonValidator,
        schema: &'static str,
    },
}

impl ParamKind {
    /// Short type name for `pvr-graph nodes`.
    pub fn type_name(&self) -> String {
        match self {
            ParamKind::Bool => "bool".into(),
            ParamKind::Int { .. } => "int".into(),
            ParamKind::Float { .. } => "float".into(),
            ParamKind::Vec3 => "vec3".into(),
            ParamKind::Color => "color".into(),
            ParamKind::IntOrVec3 { .. } => "int | [int, int, int]".into(),
            ParamKind::Int2 { .. } => "[int, int]".into(),
            ParamKind::Str => "string".into(),
            ParamKind::Enum(opts) => opts.join("|"),
            ParamKind::InputPath => "path (read)".into(),
            ParamKind::OutputPath => "path (write)".into(),
            ParamKind::Animated(inner) => format!("{} | curve", inner.type_name()),
            ParamKind::Json { schema, .. } => schema.to_string(),
        }
    }

    /// Range text, if any.
    pub fn range_text(&self) -> Option<String> {
        match self {
            ParamKind::Int { min, max } | ParamKind::IntOrVec3 { min, max } | ParamKind::Int2 { min, max } => {
                Some(format!("[{min}, {max}]"))
            }
            ParamKind::Float { min, max } => Some(format!("[{}, {}]", fmt_num(*min), fmt_num(*max))),
            ParamKind::Animated(inner) => inner.range_text(),
            _ => None,
        }
    }

    /// JSON Schema fragment for this kind.
    pub fn json_schema(&self) -> J {
        let num = |min: f64, max: f64| {
            let mut m = Map::new();
            m.insert("type".into(), json!("number"));
            if min.is_finite() {
                m.insert("minimum".into(), json!(min));
            }
            if max.is_finite() {
                m.insert("maximum".into(), json!(max));
            }
            J::Object(m)
        };
        match self {
            ParamKind::Bool => json!({"oneOf": [{"type": "boolean"}, {"enum": [0, 1]}]}),
            ParamKind::Int { min, max } => {
                json!({"type": "integer", "minimum": min, "maximum": max})
            }
            ParamKind::Float { min, max } => num(*min, *max),
            ParamKind::Vec3 => {
                json!({"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3})
            }
            ParamKind::Color => json!({"oneOf": [{"type": "number"},
                {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}]}),
            ParamKind::IntOrVec3 { min, max } => json!({"oneOf": [
                {"type": "integer", "minimum": min, "maximum": max},
                {"type": "array", "items": {"type": "integer", "minimum": min, "maximum": max}, "minItems": 3, "maxItems": 3}]}),
            ParamKind::Int2 { min, max } => json!({"type": "array",
                "items": {"type": "integer", "minimum": min, "maximum": max}, "minItems": 2, "maxItems": 2}),
            ParamKind::Str | ParamKind::InputPath | ParamKind::OutputPath => {
                json!({"type": "string"})
            }
            ParamKind::Enum(opts) => json!({"enum": opts}),
            ParamKind::Animated(inner) => json!({"oneOf": [inner.json_schema(), {
                "type": "object", "required": ["curve"], "additionalProperties": false,
                "properties": {"curve": {"type": "array", "items": {"type": "array", "minItems": 2, "maxItems": 2}}}}]}),
            ParamKind::Json { .. } => json!({}),
        }
    }
}

fn fmt_num(x: f64) -> String {
    if x == f64::INFINITY {
        "inf".into()
    } else if x == f64::NEG_INFINITY {
        "-inf".into()
    } else {
        format!("{x}")
    }
}

#[derive(Clone)]
pub struct ParamSpec {
    pub name: &'static str,
    pub kind: ParamKind,
    /// Default (already normalised). `None` means optional with no value.
    pub default: Option<J>,
    /// Required params have no default and must be given.
    pub required: bool,
    pub doc: &'static str,
    /// A lighting-only param (a light's intensity): results scale linearly with it, so
    /// it is left out of unlit keys and a node can re-mix what it cached under them
    /// (see [`crate::sub_result`]). It is in the node's key like any other param.
    pub lighting: bool,
    /// A resource param (a memory budget): it changes how a node computes, never what,
    /// so it is left out of every key and changing it reuses cached results.
    pub resource: bool,
}

impl ParamSpec {
    pub fn new(name: &'static str, kind: ParamKind, default: J, doc: &'static str) -> Self {
        ParamSpec { name, kind, default: Some(default), required: false, doc, lighting: false, resource: false }
    }
    pub fn optional(name: &'static str, kind: ParamKind, doc: &'static str) -> Self {
        ParamSpec { name, kind, default: None, required: false, doc, lighting: false, resource: false }
    }
    pub fn required(name: &'static str, kind: ParamKind, doc: &'static str) -> Self {
        ParamSpec { name, kind, default: None, required: true, doc, lighting: false, resource: false }
    }
    /// Marks the param lighting-only.
    pub fn lighting(mut self) -> Self {
        self.lighting = true;
        self
    }
    /// Marks the param a resource param (left out of keys).
    pub fn resource(mut self) -> Self {
        self.resource = true;
        self
    }
}

/// Checks and normalises one value. Errors are (sub-path suffix, message).
pub fn normalize(kind: &ParamKind, v: &J) -> Result<J, Vec<(String, String)>> {
    let one = |m: String| Err(vec![(String::new(), m)]);
    match kind {
        ParamKind::Bool => match v {
            J::Bool(b) => Ok(J::Bool(*b)),
            J::Number(n) if n.as_i64() == Some(0) => Ok(J::Bool(false)),
            J::Number(n) if n.as_i64() == Some(1) => Ok(J::Bool(true)),
            _ => one(format!("expected a boolean (true/false or 0/1), got {}", describe(v))),
        },
        ParamKind::Int { min, max } => int_in(v, *min, *max).map(|i| json!(i)).or_else(one),
        ParamKind::Float { min, max } => float_in(v, *min, *max).map(|f| json!(f)).or_else(one),
        ParamKind::Vec3 => vec3(v).map(|a| json!(a)),
        ParamKind::Color => match v {
            J::Number(_) => float_in(v, f64::NEG_INFINITY, f64::INFINITY).map(|f| json!([f, f, f])).or_else(one),
            _ => vec3(v).map(|a| json!(a)),
        },
        ParamKind::IntOrVec3 { min, max } => match v {
            J::Number(_) => int_in(v, *min, *max).map(|i| json!(i)).or_else(one),
            J::Array(items) if items.len() == 3 => {
                let mut out = Vec::new();
                let mut errs = Vec::new();
                for (i, it) in items.iter().enumerate() {
                    match int_in(it, *min, *max) {
                        Ok(x) => out.push(x),
                        Err(m) => errs.push((format!("[{i}]"), m)),
                    }
                }
                if errs.is_empty() {
                    Ok(json!(out))
                } else {
                    Err(errs)
                }
            }
            _ => one(format!("expected an integer or [x, y, z] of integers, got {}", describe(v))),
        },
        ParamKind::Int2 { min, max } => match v {
            J::Array(items) if items.len() == 2 => {
                let mut out = Vec::new();
                let mut errs = Vec::new();
                for (i, it) in items.iter().enumerate() {
                    match int_in(it, *min, *max) {
                        Ok(x) => out.push(x),
                        Err(m) => errs.push((format!("[{i}]"), m)),
                    }
                }
                if errs.is_empty() {
                    Ok(json!(out))
                } else {
                    Err(errs)
                }
            }
            _ => one(format!("expected [x, y] of integers, got {}", describe(v))),
        },
        ParamKind::Str | ParamKind::InputPath | ParamKind::OutputPath => match v {
            J::String(s) if !s.is_empty() || matches!(kind, ParamKind::Str) => Ok(J::String(s.clone())),
            J::String(_) => one("expected a non-empty path".into()),
            _ => one(format!("expected a string, got {}", describe(v))),
        },
        ParamKind::Enum(opts) => match v {
            J::String(s) if opts.contains(&s.as_str()) => Ok(v.clone()),
            J::String(s) => {
                let hint =
                    suggest(s, opts.iter().copied()).map(|m| format!(" (did you mean '{m}'?)")).unwrap_or_default();
                one(format!("'{s}' is not one of {}{hint}", opts.join(", ")))
            }
            _ => one(format!("expected one of {}, got {}", opts.join(", "), describe(v))),
        },
        ParamKind::Animated(inner) => match v {
            J::Object(m) if m.contains_key("curve") => normalize_curve(inner, m),
            J::Object(_) => one("expected a constant or {\"curve\": [[t, value], ...]}".into()),
            _ => normalize(inner, v),
        },
        ParamKind::Json { validator, .. } => validator(v),
    }
}

fn normalize_curve(inner: &ParamKind, m: &Map<String, J>) -> Result<J, Vec<(String, String)>> {
    let mut errs = Vec::new();
    for k in m.keys().filter(|k| k.as_str() != "curve") {
        errs.push((format!(".{k}"), format!("unknown key '{k}' in curve (only 'curve' is allowed)")));
    }
    let samples = match &m["curve"] {
        J::Array(s) if !s.is_empty() => s,
        _ => return Err(vec![(".curve".into(), "expected a non-empty list of [t, value] pairs".into())]),
    };
    let mut out = Vec::new();
    let mut last_t = f64::NEG_INFINITY;
    for (i, s) in samples.iter().enumerate() {
        let path = format!(".curve[{i}]");
        match s {
            J::Array(pair) if pair.len() == 2 => {
                let t = match float_in(&pair[0], 0.0, 1.0) {
                    Ok(t) => t,
                    Err(msg) => {
                        errs.push((format!("{path}[0]"), msg));
                        continue;
                    }
                };
                if t <= last_t {
                    errs.push((format!("{path}[0]"), "curve times must increase".into()));
                }
                last_t = t;
                match normalize(inner, &pair[1]) {
                    Ok(v) => out.push(json!([t, v])),
                    Err(e) => errs.extend(e.into_iter().map(|(p, m)| (format!("{path}[1]{p}"), m))),
                }
            }
            _ => errs.push((path, "expected a [t, value] pair".into())),
        }
    }
    if errs.is_empty() {
        Ok(json!({ "curve": out }))
    } else {
        Err(errs)
    }
}

pub fn describe(v: &J) -> String {
    match v {
        J::Null => "null".into(),
        J::Bool(b) => format!("boolean {b}"),
        J::Number(n) => format!("number {n}"),
        J::String(s) => format!("string \"{s}\""),
        J::Array(a) => format!("a list of {}", a.len()),
        J::Object(_) => "an object".into(),
    }
}

fn float_in(v: &J, min: f64, max: f64) -> Result<f64, String> {
    let f = match v {
        J::Number(n) => n.as_f64().ok_or_else(|| "number out of range".to_string())?,
        _ => return Err(format!("expected a number, got {}", describe(v))),
    };
    if !f.is_finite() {
        return Err(format!("{f} is not a finite number"));
    }
    if f < min || f > max {
        return Err(format!("{f} is out of range [{}, {}]", fmt_num(min), fmt_num(max)));
    }
    Ok(f)
}

fn int_in(v: &J, min: i64, max: i64) -> Result<i64, String> {
    let i = match v {
        J::Number(n) => match n.as_i64() {
            Some(i) => i,
            None => match n.as_f64() {
                Some(f) if f.fract() == 0.0 && f.abs() < 9e15 => f as i64,
                _ => return Err(format!("expected an integer, got {}", describe(v))),
            },
        },
        _ => return Err(format!("expected an integer, got {}", describe(v))),
    };
    if i < min || i > max {
        return Err(format!("{i} is out of range [{min}, {max}]"));
    }
    Ok(i)
}

fn vec3(v: &J) -> Result<[f64; 3], Vec<(String, String)>> {
    match v {
        J::Array(items) if items.len() == 3 => {
            let mut out = [0.0; 3];
            let mut errs = Vec::new();
            for (i, it) in items.iter().enumerate() {
                match float_in(it, f64::NEG_INFINITY, f64::INFINITY) {
                    Ok(f) => out[i] = f,
                    Err(m) => errs.push((format!("[{i}]"), m)),
                }
            }
            if errs.is_empty() {
                Ok(out)
            } else {
                Err(errs)
            }
        }
        _ => Err(vec![(String::new(), format!("expected [x, y, z], got {}", describe(v)))]),
    }
}

/// The closest candidate by edit distance, if it is close enough to be a likely typo.
pub fn suggest<'a>(word: &str, candidates: impl Iterator<Item = &'a str>) -> Option<&'a str> {
    candidates
        .map(|c| (strsim::damerau_levenshtein(&word.to_lowercase(), &c.to_lowercase()), c))
        .filter(|(d, c)| *d <= 2.max(c.len() / 3))
        .min_by_key(|(d, _)| *d)
        .map(|(_, c)| c)
}

/// A node's normalised parameters, with typed accessors. Every declared parameter with a
/// default is present.
#[derive(Clone, Debug)]
pub struct Params {
    pub values: Map<String, J>,
    /// Folder that relative paths resolve against (the graph file's folder).
    pub base_dir: PathBuf,
}

impl Params {
    pub fn new(values: Map<String, J>, base_dir: PathBuf) -> Self {
        Params { values, base_dir }
    }
    pub fn get(&self, name: &str) -> Option<&J> {
        self.values.get(name).filter(|v| !v.is_null())
    }
    pub fn f64(&self, name: &str) -> f64 {
        self.get(name).and_then(J::as_f64).unwrap_or(0.0)
    }
    pub fn f32(&self, name: &str) -> f32 {
        self.f64(name) as f32
    }
    pub fn i64(&self, name: &str) -> i64 {
        self.get(name).and_then(J::as_i64).unwrap_or(0)
    }
    pub fn bool(&self, name: &str) -> bool {
        self.get(name).and_then(J::as_bool).unwrap_or(false)
    }
    pub fn str(&self, name: &str) -> &str {
        self.get(name).and_then(J::as_str).unwrap_or("")
    }
    pub fn vec3(&self, name: &str) -> [f64; 3] {
        self.get(name).map(json_vec3).unwrap_or([0.0; 3])
    }
    /// `[x, y, z]` of ints; a single int is repeated.
    pub fn ivec3(&self, name: &str) -> [i64; 3] {
        if let Some(i) = self.get(name).and_then(J::as_i64) {
            return [i; 3];
        }
        let v = self.get(name).and_then(J::as_array);
        let mut out = [0; 3];
        if let Some(a) = v {
            for (o, x) in out.iter_mut().zip(a) {
                *o = x.as_i64().unwrap_or(0);
            }
        }
        out
    }
    pub fn int2(&self, name: &str) -> [i64; 2] {
        let v = self.get(name).and_then(J::as_array);
        let mut out = [0; 2];
        if let Some(a) = v {
            for (o, x) in out.iter_mut().zip(a) {
                *o = x.as_i64().unwrap_or(0);
            }
        }
        out
    }
    /// A path param resolved against the graph's folder.
    pub fn path(&self, name: &str) -> PathBuf {
        resolve_path(&self.base_dir, self.str(name))
    }
    /// Samples of an animated param: one `(0, v)` sample for a constant.
    pub fn curve(&self, name: &str) -> Vec<(f64, J)> {
        match self.get(name) {
            Some(J::Object(m)) => m
                .get("curve")
                .and_then(J::as_array)
                .map(|s| s.iter().filter_map(|p| Some((p.get(0)?.as_f64()?, p.get(1)?.clone()))).collect())
                .unwrap_or_default(),
            Some(v) => vec![(0.0, v.clone())],
            None => Vec::new(),
        }
    }
}

pub fn json_vec3(v: &J) -> [f64; 3] {
    let mut out = [0.0; 3];
    if let Some(a) = v.as_array() {
        for (o, x) in out.iter_mut().zip(a) {
            *o = x.as_f64().unwrap_or(0.0);
        }
    } else if let Some(f) = v.as_f64() {
        out = [f; 3];
    }
    out
}

pub fn resolve_path(base: &Path, p: &str) -> PathBuf {
    let path = Path::new(p);
    if path.is_absolute() {
        path.to_path_buf()
    } else {
        base.join(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_accept_zero_and_one() {
        assert_eq!(normalize(&ParamKind::Bool, &json!(1)).unwrap(), json!(true));
        assert_eq!(normalize(&ParamKind::Bool, &json!(false)).unwrap(), json!(false));
        assert!(normalize(&ParamKind::Bool, &json!(2)).is_err());
    }

    #[test]
    fn integers_normalise_to_floats_for_float_params() {
        let k = ParamKind::Float { min: 0.0, max: 10.0 };
        assert_eq!(normalize(&k, &json!(1)).unwrap(), normalize(&k, &json!(1.0)).unwrap());
        assert!(normalize(&k, &json!(11)).unwrap_err()[0].1.contains("out of range"));
    }

    #[test]
    fn grey_colour_expands_to_three_channels() {
        assert_eq!(normalize(&ParamKind::Color, &json!(2)).unwrap(), json!([2.0, 2.0, 2.0]));
    }

    #[test]
    fn curves_need_increasing_times_in_unit_range() {
        let k = ParamKind::Animated(Box::new(ParamKind::Vec3));
        assert!(normalize(&k, &json!({"curve": [[0, [0, 0, 0]], [1, [1, 0, 0]]]})).is_ok());
        let e = normalize(&k, &json!({"curve": [[0.5, [0, 0, 0]], [0.2, [1, 0, 0]]]})).unwrap_err();
        assert_eq!(e[0].0, ".curve[1][0]");
        assert!(normalize(&k, &json!({"curve": [[2, [0, 0, 0]]]})).is_err());
    }

    #[test]
    fn suggestions_find_typos() {
        let c = ["resolution", "voxel_size", "mapping"];
        assert_eq!(suggest("resolutoin", c.iter().copied()), Some("resolution"));
        assert_eq!(suggest("zzzzzz", c.iter().copied()), None);
    }
}
