//! Attribute tables (PVR `AttrTable`): columns of int[N], float[N], vector and string
//! attributes, and PVR's lookup rule (`AttrVisitor`): an attribute of the same name and
//! type wins, else the primitive's param, else the default. A same-named attribute of
//! another type is ignored, as in PVR, but reported.

#[derive(Clone, Debug, PartialEq)]
pub enum AttrData {
    Int {
        size: usize,
        values: Vec<i32>,
    },
    Float {
        size: usize,
        values: Vec<f32>,
    },
    Vector(Vec<[f32; 3]>),
    /// Index into `table`; entry 0 is "".
    Str {
        table: Vec<String>,
        indices: Vec<i32>,
    },
}

impl AttrData {
    pub fn type_name(&self) -> String {
        match self {
            AttrData::Int { size, .. } => format!("int[{size}]"),
            AttrData::Float { size, .. } => format!("float[{size}]"),
            AttrData::Vector(_) => "vector".into(),
            AttrData::Str { .. } => "string".into(),
        }
    }
    pub fn len(&self) -> usize {
        match self {
            AttrData::Int { size, values } => values.len() / (*size).max(1),
            AttrData::Float { size, values } => values.len() / (*size).max(1),
            AttrData::Vector(v) => v.len(),
            AttrData::Str { indices, .. } => indices.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    fn bytes(&self) -> usize {
        match self {
            AttrData::Int { values, .. } => values.len() * 4,
            AttrData::Float { values, .. } => values.len() * 4,
            AttrData::Vector(v) => v.len() * 12,
            AttrData::Str { table, indices } => indices.len() * 4 + table.iter().map(String::len).sum::<usize>(),
        }
    }
}

/// The type a primitive reads an attribute as.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AttrType {
    Int,
    Float,
    Vector,
}

impl AttrType {
    fn name(self) -> &'static str {
        match self {
            AttrType::Int => "int",
            AttrType::Float => "float",
            AttrType::Vector => "vector",
        }
    }
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct AttrTable {
    pub len: usize,
    pub attrs: Vec<(String, AttrData)>,
}

impl AttrTable {
    pub fn get(&self, name: &str) -> Option<&AttrData> {
        self.attrs.iter().find(|(n, _)| n == name).map(|(_, a)| a)
    }

    pub fn bytes(&self) -> usize {
        self.attrs.iter().map(|(_, a)| a.bytes()).sum()
    }

    /// If `name` exists with a type other than `want` (or an array size other than 1),
    /// the warning PVR does not give: the attribute is ignored.
    pub fn mismatch_warning(&self, name: &str, want: AttrType, prim: &str) -> Option<String> {
        let a = self.get(name)?;
        let ok = matches!(
            (a, want),
            (AttrData::Int { size: 1, .. }, AttrType::Int)
                | (AttrData::Float { size: 1, .. }, AttrType::Float)
                | (AttrData::Vector(_), AttrType::Vector)
        );
        (!ok).then(|| {
            format!("attribute '{name}' is {} but {prim} reads '{name}' as {}; it is ignored (as in PVR) and the parameter is used", a.type_name(), want.name())
        })
    }

    pub fn float(&self, name: &str) -> Option<&[f32]> {
        match self.get(name)? {
            AttrData::Float { size: 1, values } => Some(values),
            _ => None,
        }
    }
    pub fn int(&self, name: &str) -> Option<&[i32]> {
        match self.get(name)? {
            AttrData::Int { size: 1, values } => Some(values),
            _ => None,
        }
    }
    pub fn vector(&self, name: &str) -> Option<&[[f32; 3]]> {
        match self.get(name)? {
            AttrData::Vector(v) => Some(v),
            _ => None,
        }
    }
}

/// A per-element value resolved once per primitive: the attribute column if it exists
/// with the right type, else the constant (the node's param or its PVR default).
pub enum Lookup<'a, T: Copy> {
    Column(&'a [T]),
    Constant(T),
}

impl<T: Copy> Lookup<'_, T> {
    #[inline]
    pub fn at(&self, i: usize) -> T {
        match self {
            Lookup::Column(c) => c[i],
            Lookup::Constant(v) => *v,
        }
    }
}

impl AttrTable {
    pub fn lookup_float(&self, name: &str, param: f32) -> Lookup<'_, f32> {
        self.float(name).map(Lookup::Column).unwrap_or(Lookup::Constant(param))
    }
    pub fn lookup_int(&self, name: &str, param: i32) -> Lookup<'_, i32> {
        self.int(name).map(Lookup::Column).unwrap_or(Lookup::Constant(param))
    }
    pub fn lookup_vector(&self, name: &str, param: [f32; 3]) -> Lookup<'_, [f32; 3]> {
        self.vector(name).map(Lookup::Column).unwrap_or(Lookup::Constant(param))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> AttrTable {
        AttrTable {
            len: 2,
            attrs: vec![
                ("radius".into(), AttrData::Float { size: 1, values: vec![0.5, 0.25] }),
                ("density".into(), AttrData::Float { size: 1, values: vec![1.0, 1.0] }),
            ],
        }
    }

    #[test]
    fn same_name_and_type_wins_over_param() {
        let t = table();
        assert_eq!(t.lookup_float("radius", 1.0).at(1), 0.25);
        assert_eq!(t.lookup_float("missing", 1.0).at(1), 1.0);
    }

    #[test]
    fn same_name_other_type_is_ignored_with_warning() {
        let t = table();
        assert_eq!(t.lookup_vector("density", [50.0; 3]).at(0), [50.0; 3]);
        let w = t.mismatch_warning("density", AttrType::Vector, "PyroclasticPoint").unwrap();
        assert!(w.contains("float[1]") && w.contains("vector"), "{w}");
        assert!(t.mismatch_warning("radius", AttrType::Float, "Point").is_none());
    }
}
