//! The named parameter store and its binding onto a tape.
//!
//! ```text
//! ParamStore (names, tensors, in registration order)
//!    -- bind(tape) -->  Bound (one Var per parameter, the tape's first nodes)
//!    -- layers look up Bound::var(ParamId) during forward
//!    -- tape.backward(loss); Bound::grads(tape) -> Vec<Tensor> in store order
//!    -- Adam::step(store, grads); Bound::load(tape, store) copies new values in
//! ```
//!
//! Layers never own tensors: they hold [`ParamId`]s (indices into the store) and their
//! hyper-parameters, so one model description can run on any tape, and a gradient check can
//! hand in parameter `Var`s of its own ([`Bound::from_vars`]).

use crate::autodiff::{Real, Tape, Tensor, Var};

use super::error::{NnError, Result};

/// The index of a parameter in its [`ParamStore`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ParamId(pub(crate) usize);

impl ParamId {
    /// The position of the parameter in store order.
    pub fn index(self) -> usize {
        self.0
    }
}

/// Named parameter tensors in a fixed (registration) order.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamStore<T: Real> {
    names: Vec<String>,
    values: Vec<Tensor<T>>,
}

impl<T: Real> Default for ParamStore<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Real> ParamStore<T> {
    /// An empty store.
    pub fn new() -> Self {
        ParamStore { names: Vec::new(), values: Vec::new() }
    }

    /// Registers a parameter; names must be unique (e.g. `"cnn.c1.w"`).
    pub fn add(&mut self, name: impl Into<String>, value: Tensor<T>) -> Result<ParamId> {
        let name = name.into();
        if self.names.contains(&name) {
            return Err(NnError::DuplicateParam(name));
        }
        self.names.push(name);
        self.values.push(value.as_standard_layout().into_owned());
        Ok(ParamId(self.values.len() - 1))
    }

    /// Number of parameter tensors.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// Whether the store holds no parameter.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// Total number of scalar parameters.
    pub fn num_elements(&self) -> usize {
        self.values.iter().map(Tensor::len).sum()
    }

    /// The parameter names in store order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The parameter values in store order.
    pub fn values(&self) -> &[Tensor<T>] {
        &self.values
    }

    /// Mutable parameter values in store order (shapes must be kept).
    pub fn values_mut(&mut self) -> &mut [Tensor<T>] {
        &mut self.values
    }

    /// `(name, value)` pairs in store order.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &Tensor<T>)> {
        self.names.iter().map(String::as_str).zip(&self.values)
    }

    /// The value of a parameter.
    pub fn get(&self, id: ParamId) -> &Tensor<T> {
        &self.values[id.0]
    }

    /// The id of the parameter with this name.
    pub fn id(&self, name: &str) -> Option<ParamId> {
        self.names.iter().position(|n| n == name).map(ParamId)
    }

    /// Records every parameter on `tape` (as differentiable leaves on a recording tape,
    /// constants on an inference tape), in store order. Bind once, then reuse the bound
    /// parameters across passes with `tape.truncate(bound.len())`.
    pub fn bind(&self, tape: &mut Tape<T>) -> Bound {
        Bound { vars: self.values.iter().map(|v| tape.param(v.clone())).collect() }
    }
}

/// The tape variables of a store's parameters, in store order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Bound {
    vars: Vec<Var>,
}

impl Bound {
    /// Parameter variables supplied from elsewhere (e.g. a gradient check's inputs), which
    /// must be in store order.
    pub fn from_vars(vars: Vec<Var>) -> Self {
        Bound { vars }
    }

    /// The variable of a parameter.
    pub fn var(&self, id: ParamId) -> Var {
        self.vars[id.0]
    }

    /// The bound variables in store order.
    pub fn vars(&self) -> &[Var] {
        &self.vars
    }

    /// Number of bound parameters.
    pub fn len(&self) -> usize {
        self.vars.len()
    }

    /// Whether nothing is bound.
    pub fn is_empty(&self) -> bool {
        self.vars.is_empty()
    }

    /// The gradient of the tape's last backward with respect to every parameter, in store
    /// order; a parameter no gradient reached gets zeros (so callers can always average and
    /// step in a fixed order).
    pub fn grads<T: Real>(&self, tape: &Tape<T>) -> Vec<Tensor<T>> {
        self.vars
            .iter()
            .map(|&v| tape.grad(v).cloned().unwrap_or_else(|| Tensor::zeros(tape.value(v).raw_dim())))
            .collect()
    }

    /// Copies the store's current values into the bound leaves (after an optimizer step).
    pub fn load<T: Real>(&self, tape: &mut Tape<T>, store: &ParamStore<T>) -> Result<()> {
        for ((&v, value), name) in self.vars.iter().zip(store.values()).zip(store.names()) {
            let leaf = tape.leaf_mut(v)?;
            if leaf.shape() != value.shape() {
                return Err(NnError::Param {
                    name: name.clone(),
                    reason: format!("bound with shape {:?}, store has {:?}", leaf.shape(), value.shape()),
                });
            }
            match (leaf.as_slice_mut(), value.as_slice()) {
                (Some(dst), Some(src)) => dst.copy_from_slice(src),
                _ => leaf.assign(value),
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_counted() {
        let mut s = ParamStore::<f32>::new();
        let a = s.add("a", Tensor::zeros(vec![2, 3])).unwrap();
        let b = s.add("b", Tensor::zeros(vec![4])).unwrap();
        assert!(matches!(s.add("a", Tensor::zeros(vec![1])), Err(NnError::DuplicateParam(n)) if n == "a"));
        assert_eq!((s.len(), s.num_elements()), (2, 10));
        assert_eq!((s.id("b"), s.id("c")), (Some(b), None));
        assert_eq!(s.iter().map(|(n, _)| n).collect::<Vec<_>>(), ["a", "b"]);
        assert_eq!(a.index(), 0);
    }

    #[test]
    fn bound_parameters_get_gradients_and_reload_in_place() {
        let mut s = ParamStore::<f64>::new();
        let w = s.add("w", Tensor::from_elem(vec![2], 3.0)).unwrap();
        let unused = s.add("unused", Tensor::from_elem(vec![3], 1.0)).unwrap();
        let mut tape = Tape::new();
        let bound = s.bind(&mut tape);
        let y = tape.square(bound.var(w));
        let l = tape.sum_all(y);
        tape.backward(l).unwrap();
        let g = bound.grads(&tape);
        assert_eq!(g[w.index()].as_slice().unwrap(), &[6.0, 6.0]);
        assert_eq!(g[unused.index()].as_slice().unwrap(), &[0.0; 3], "no gradient flowed: zeros");
        s.values_mut()[0].fill(-1.0);
        tape.truncate(bound.len());
        bound.load(&mut tape, &s).unwrap();
        assert_eq!(tape.value(bound.var(w)).as_slice().unwrap(), &[-1.0, -1.0]);
    }
}
