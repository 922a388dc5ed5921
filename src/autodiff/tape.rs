//! The tape: a plain `Vec` of nodes addressed by integer ids ([`Var`]).
//!
//! Recording a computation appends one node per op, holding the op's output value and the op
//! itself: a small struct with the ids of its inputs and any saved intermediate, which
//! implements the crate's `Backward` trait (its name, its inputs, its backward pass and, for
//! ops that save pool buffers, how to give them back). Because a node can only refer to nodes
//! recorded before it, the tape is already in topological order, and backward reads like
//! micrograd's:
//!
//! ```text
//! for node in nodes[..=output].rev():   // no sort, no hash map, the same order every time
//!     if node has an op and a gradient g:
//!         node.op.backward(acc, node.value, g)   // each input's grad += its contribution
//! ```
//!
//! Every backward *accumulates* (`+=`) into its inputs' gradients, so a value used twice
//! receives both contributions. With profiling on, the loop times that one call.
//!
//! The ops live in the files of [`super::ops`], one file per family: for each op, its forward
//! method on [`Tape`] and its backward side by side. In `unary.rs` and `binary.rs` every
//! elementwise function is one type (its name, definition and fast forms together) that one
//! generic recorded op applies; the module docs there say how to add one.
//!
//! Two modes:
//! - [`Tape::new`] records ops for backward.
//! - [`Tape::inference`] computes values only: no op, index vector or saved intermediate is kept,
//!   and `backward` is an error. Rollouts call the network thousands of times this way.
//!
//! [`Tape::reset`] empties a tape for the next step while keeping its allocations: the node
//! `Vec`'s capacity and every value and gradient buffer, which go to a buffer pool that later
//! ops draw from, so a training loop stops paying for fresh page-faulting allocations. The pool
//! keeps as many buffers of each size as the last step drew, so it cannot grow step after step
//! (the pool is [`super::pool`]).

use std::sync::Arc;
use std::time::{Duration, Instant};

use ndarray::{ArrayD, IxDyn};

use super::error::{AutodiffError, Result};
use super::kernels;
use super::pool::BufferPool;
use super::profile::Profile;
use super::scalar::Real;

/// A tensor: an owned, dynamically-shaped, row-major ndarray.
pub type Tensor<T> = ArrayD<T>;

/// A shared index vector (gather rows, scatter targets, segment ids). Shared because a graph's
/// edge lists are reused by every layer of a forward pass.
pub type Indices = Arc<[usize]>;

/// The id of a value recorded on a [`Tape`]. Only meaningful for the tape that created it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Var(pub(crate) usize);

impl Var {
    /// The position of this value on its tape.
    pub fn id(self) -> usize {
        self.0
    }
}

/// One recorded op: its name, its inputs, its backward pass and what that pass needs saved.
///
/// Each op defines a struct holding its inputs (and any saved intermediate) next to its forward
/// in `autodiff::ops::*`, and implements this trait for it; a recording tape keeps it boxed on
/// the op's output node. Like micrograd's `_backward`, `backward` *accumulates*: it adds each
/// input's contribution to that input's gradient slot (`acc.add`, or `+=` into `acc.slot`).
pub(crate) trait Backward<T: Real>: Send + Sync {
    /// The op's name, as the profiler shows it.
    fn name(&self) -> &'static str;

    /// The op's inputs, in order (the profiler labels an op with their shapes).
    fn inputs(&self) -> Vec<Var>;

    /// Accumulates the inputs' gradients from the op's output `y` and its gradient `g`.
    fn backward(&self, acc: &mut GradSlots<'_, T>, y: &Tensor<T>, g: &Tensor<T>);

    /// Gives the buffers the op saved for backward back to the pool when the tape is reset or
    /// truncated (for ops that saved none, there is nothing to give back).
    fn recycle(self: Box<Self>, _pool: &mut BufferPool<T>) {}
}

/// `a` in row-major layout, copying only when it is not already.
pub(crate) fn row_major<T: Real>(a: Tensor<T>) -> Tensor<T> {
    if a.is_standard_layout() {
        a
    } else {
        a.as_standard_layout().into_owned()
    }
}

/// Flat views of a tensor's elements in row-major order, the form every op kernel reads and
/// writes.
///
/// Every tensor a tape holds is in row-major (standard) layout: leaves and backward seeds pass
/// through [`row_major`], and op outputs and gradients are built from pool buffers in that
/// layout. So these views fail only on a broken invariant (a bug in this crate), never on user
/// input, and the one `expect` that says so lives here instead of in every kernel call.
pub(crate) trait Flat<T> {
    /// The elements, row-major.
    fn flat(&self) -> &[T];
    /// The elements, row-major, writable.
    fn flat_mut(&mut self) -> &mut [T];
}

impl<T> Flat<T> for Tensor<T> {
    fn flat(&self) -> &[T] {
        self.as_slice().expect("a tape tensor is row-major")
    }

    fn flat_mut(&mut self) -> &mut [T] {
        self.as_slice_mut().expect("a tape tensor is row-major")
    }
}

struct Node<T: Real> {
    value: Tensor<T>,
    /// How the value was computed, for backward; `None` for a leaf (a constant or parameter)
    /// and for any value no gradient flows through.
    op: Option<Box<dyn Backward<T>>>,
    requires_grad: bool,
}

/// A recording of a computation, and its reverse-mode gradients once [`Tape::backward`] ran.
pub struct Tape<T: Real> {
    nodes: Vec<Node<T>>,
    grads: Vec<Option<Tensor<T>>>,
    record: bool,
    pub(crate) pool: BufferPool<T>,
    profile: Option<Box<Profile>>,
}

impl<T: Real> Default for Tape<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Real> Tape<T> {
    /// A tape that records every op for a later [`Tape::backward`].
    pub fn new() -> Self {
        Tape { nodes: Vec::new(), grads: Vec::new(), record: true, pool: BufferPool::default(), profile: None }
    }

    /// A tape that only computes values (no backward graph, no saved intermediates).
    pub fn inference() -> Self {
        Tape { record: false, ..Self::new() }
    }

    /// Turns the op-level profiler on (with empty timings) or off; see [`super::profile`].
    pub fn set_profiling(&mut self, on: bool) {
        self.profile = on.then(|| Box::new(Profile::default()));
    }

    /// The timings collected since profiling was turned on, if it is on.
    pub fn profile(&self) -> Option<&Profile> {
        self.profile.as_deref()
    }

    /// A profiler label: the op name and its inputs' shapes, e.g. `matmul [3,4]x[4,5]`.
    fn label(&self, name: &str, inputs: &[Var]) -> String {
        let shapes: Vec<String> = inputs
            .iter()
            .map(|v| {
                let dims: Vec<String> = self.nodes[v.0].value.shape().iter().map(usize::to_string).collect();
                format!("[{}]", dims.join(","))
            })
            .collect();
        format!("{name} {}", shapes.join("x"))
    }

    /// Whether this tape records ops for backward.
    pub fn is_recording(&self) -> bool {
        self.record
    }

    /// Number of values recorded so far.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Whether nothing has been recorded.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// Forgets every value and gradient but keeps the allocations for the next step.
    /// All [`Var`]s of this tape become invalid.
    pub fn reset(&mut self) {
        self.truncate(0);
    }

    /// Forgets every value recorded after the first `len` (and every gradient), keeping the
    /// allocations. A model binds its parameters once as the tape's first nodes, then calls
    /// `truncate(n_params)` between steps, so parameters are not copied onto the tape per pass.
    pub fn truncate(&mut self, len: usize) {
        while self.nodes.len() > len {
            let node = self.nodes.pop().expect("len > 0");
            self.recycle_node(node);
        }
        for g in self.grads.drain(..).flatten() {
            self.pool.recycle(g);
        }
        self.pool.trim();
    }

    fn recycle_node(&mut self, node: Node<T>) {
        self.pool.recycle(node.value);
        if let Some(op) = node.op {
            op.recycle(&mut self.pool);
        }
    }

    /// Mutable access to a leaf's value (a constant or parameter), e.g. to load updated
    /// weights into a tape that keeps its parameters (see [`Tape::truncate`]). The shape must
    /// not change; values computed from the leaf earlier are *not* recomputed.
    pub fn leaf_mut(&mut self, v: Var) -> Result<&mut Tensor<T>> {
        match &mut self.nodes[v.0] {
            Node { op: None, value, .. } if value.is_standard_layout() => Ok(value),
            _ => Err(AutodiffError::Invalid { op: "leaf_mut", reason: format!("node {} is not a leaf", v.0) }),
        }
    }

    /// Records a constant input: no gradient is computed for it.
    pub fn constant(&mut self, value: Tensor<T>) -> Var {
        self.push_leaf(value.into_dyn(), false)
    }

    /// Records a parameter (or any input to differentiate with respect to). On an inference
    /// tape it is a constant.
    pub fn param(&mut self, value: Tensor<T>) -> Var {
        let rg = self.record;
        self.push_leaf(value.into_dyn(), rg)
    }

    /// Records a constant copied from a slice with the given shape.
    pub fn constant_from(&mut self, shape: &[usize], data: &[T]) -> Result<Var> {
        if shape.iter().product::<usize>() != data.len() {
            return Err(AutodiffError::Shape {
                op: "constant_from",
                lhs: vec![data.len()],
                rhs: shape.to_vec(),
                reason: "data length must equal the product of the shape".into(),
            });
        }
        let mut buf = self.pool.zeros(data.len());
        buf.copy_from_slice(data);
        let value = self.array(shape, buf);
        Ok(self.push_leaf(value, false))
    }

    fn push_leaf(&mut self, value: Tensor<T>, requires_grad: bool) -> Var {
        if let Some(p) = self.profile.as_mut() {
            p.mark = Some(Instant::now());
        }
        self.nodes.push(Node { value: row_major(value), op: None, requires_grad });
        Var(self.nodes.len() - 1)
    }

    /// The value of a recorded variable.
    ///
    /// # Panics
    /// If `v` does not belong to this tape (a programming error, like an out-of-bounds index).
    pub fn value(&self, v: Var) -> &Tensor<T> {
        &self.nodes[v.0].value
    }

    /// The shape of a recorded variable.
    pub fn shape(&self, v: Var) -> &[usize] {
        self.nodes[v.0].value.shape()
    }

    /// Whether a gradient flows to this variable.
    pub fn requires_grad(&self, v: Var) -> bool {
        self.nodes[v.0].requires_grad
    }

    /// The gradient of the last [`Tape::backward`]'s output with respect to `v`, if any flowed.
    pub fn grad(&self, v: Var) -> Option<&Tensor<T>> {
        self.grads.get(v.0).and_then(Option::as_ref)
    }

    /// An array of `shape` over a buffer (which must have the right length).
    pub(crate) fn array(&self, shape: &[usize], buf: Vec<T>) -> Tensor<T> {
        ArrayD::from_shape_vec(IxDyn(shape), buf).expect("internal: buffer length matches shape")
    }

    /// A zero array of `shape` from the pool.
    pub(crate) fn zeros(&mut self, shape: &[usize]) -> Tensor<T> {
        let buf = self.pool.zeros(shape.iter().product());
        self.array(shape, buf)
    }

    /// An array of `shape` from the pool with unspecified contents, for an output the caller
    /// writes completely (see [`BufferPool::overwritten`]).
    pub(crate) fn overwritten(&mut self, shape: &[usize]) -> Tensor<T> {
        let buf = self.pool.overwritten(shape.iter().product());
        self.array(shape, buf)
    }

    /// Appends an op's result. `inputs` decide whether it needs a gradient; only then is the op
    /// boxed onto the node. On an inference tape (or when no input needs one) the op and its
    /// saved data are dropped right here.
    pub(crate) fn push(&mut self, value: Tensor<T>, inputs: &[Var], op: impl Backward<T> + 'static) -> Var {
        let label = self.profile.is_some().then(|| self.label(op.name(), inputs));
        if let (Some(label), Some(p)) = (label, self.profile.as_mut()) {
            let now = Instant::now();
            p.add_forward(label, p.mark.map_or(Duration::ZERO, |m| now - m));
            p.mark = Some(now);
        }
        let requires_grad = self.record && inputs.iter().any(|v| self.nodes[v.0].requires_grad);
        let op: Option<Box<dyn Backward<T>>> = if requires_grad { Some(Box::new(op)) } else { None };
        self.nodes.push(Node { value, op, requires_grad });
        Var(self.nodes.len() - 1)
    }

    /// Reverse-mode differentiation of a scalar (one-element) output: afterwards
    /// [`Tape::grad`] holds d output / d v for every `v` that requires a gradient.
    pub fn backward(&mut self, output: Var) -> Result<()> {
        if self.nodes[output.0].value.len() != 1 {
            return Err(AutodiffError::Backward(format!(
                "the output must hold one element, got shape {:?}; use backward_with for others",
                self.shape(output)
            )));
        }
        let seed = ArrayD::from_elem(self.nodes[output.0].value.raw_dim(), T::one());
        self.backward_with(output, seed)
    }

    /// Reverse-mode differentiation seeded with `d loss / d output = seed` (any output shape).
    pub fn backward_with(&mut self, output: Var, seed: Tensor<T>) -> Result<()> {
        if !self.record {
            return Err(AutodiffError::Backward("this tape is in inference mode".into()));
        }
        if seed.shape() != self.shape(output) {
            return Err(AutodiffError::Shape {
                op: "backward_with",
                lhs: self.shape(output).to_vec(),
                rhs: seed.shape().to_vec(),
                reason: "the seed gradient must have the output's shape".into(),
            });
        }
        for g in self.grads.drain(..).flatten() {
            self.pool.recycle(g);
        }
        self.grads.resize_with(self.nodes.len(), || None);
        self.grads[output.0] = Some(row_major(seed));
        let mut grads = std::mem::take(&mut self.grads);
        for i in (0..=output.0).rev() {
            let Some(g) = grads[i].take() else { continue };
            let node = &self.nodes[i];
            if let Some(op) = &node.op {
                let timer = self.profile.is_some().then(Instant::now);
                let mut acc = GradSlots { nodes: &self.nodes, grads: &mut grads, pool: &mut self.pool };
                op.backward(&mut acc, &node.value, &g);
                if let Some(t0) = timer {
                    self.profile_backward(i, t0.elapsed());
                }
            }
            grads[i] = Some(g);
        }
        self.grads = grads;
        Ok(())
    }

    /// Adds one backward call of node `i`'s op, lasting `elapsed`, to the profile.
    fn profile_backward(&mut self, i: usize, elapsed: Duration) {
        let Some(op) = &self.nodes[i].op else { return };
        let label = self.label(op.name(), &op.inputs());
        if let Some(p) = self.profile.as_mut() {
            p.add_backward(label, elapsed);
        }
    }
}

/// What an op's [`Backward::backward`] sees: the recorded values (read-only) and the gradient
/// slots it accumulates into.
pub(crate) struct GradSlots<'a, T: Real> {
    nodes: &'a [Node<T>],
    grads: &'a mut [Option<Tensor<T>>],
    pool: &'a mut BufferPool<T>,
}

impl<'a, T: Real> GradSlots<'a, T> {
    /// The forward value of `v` (borrowed from the tape, not from `self`, so it can be held
    /// while gradient slots are written).
    pub(crate) fn value(&self, v: Var) -> &'a Tensor<T> {
        &self.nodes[v.0].value
    }

    /// Whether `v` wants a gradient (an op's backward skips the work for inputs that don't).
    pub(crate) fn wants(&self, v: Var) -> bool {
        self.nodes[v.0].requires_grad
    }

    /// A zero array of `shape` from the pool.
    pub(crate) fn zeros(&mut self, shape: &[usize]) -> Tensor<T> {
        let buf = self.pool.zeros(shape.iter().product());
        ArrayD::from_shape_vec(IxDyn(shape), buf).expect("internal: buffer length matches shape")
    }

    /// An array of `shape` with unspecified contents, for a gradient the caller writes
    /// completely (see [`BufferPool::overwritten`]).
    pub(crate) fn overwritten(&mut self, shape: &[usize]) -> Tensor<T> {
        let buf = self.pool.overwritten(shape.iter().product());
        ArrayD::from_shape_vec(IxDyn(shape), buf).expect("internal: buffer length matches shape")
    }

    /// A zero-filled scratch buffer of `len` elements from the pool (give it back with
    /// [`GradSlots::recycle_vec`]).
    pub(crate) fn buffer(&mut self, len: usize) -> Vec<T> {
        self.pool.zeros(len)
    }

    /// A scratch buffer of `len` elements with unspecified contents, for one the caller
    /// overwrites completely (no zero-filling pass; give it back with
    /// [`GradSlots::recycle_vec`]).
    pub(crate) fn overwritten_buffer(&mut self, len: usize) -> Vec<T> {
        self.pool.overwritten(len)
    }

    /// Returns a scratch buffer to the pool.
    pub(crate) fn recycle_vec(&mut self, v: Vec<T>) {
        self.pool.recycle_vec(v);
    }

    /// `grad[v] += g` (takes `g`'s buffer when `v` has no gradient yet).
    pub(crate) fn add(&mut self, v: Var, g: Tensor<T>) {
        if !self.nodes[v.0].requires_grad {
            self.pool.recycle(g);
            return;
        }
        debug_assert_eq!(g.shape(), self.nodes[v.0].value.shape(), "gradient shape of node {}", v.0);
        match &mut self.grads[v.0] {
            Some(acc) => {
                match (acc.as_slice_mut(), g.as_slice()) {
                    (Some(a), Some(b)) => kernels::add_assign(a, b),
                    _ => *acc += &g,
                }
                self.pool.recycle(g);
            }
            slot @ None => *slot = Some(row_major(g)),
        }
    }

    /// The value of `read` together with the gradient slot of `write` (see [`GradSlots::slot`]).
    pub(crate) fn value_and_slot(&mut self, read: Var, write: Var) -> (&Tensor<T>, &mut Tensor<T>) {
        self.slot(write);
        let nodes = self.nodes;
        (&nodes[read.0].value, self.grads[write.0].as_mut().expect("slot was just filled"))
    }

    /// The gradient slot of `v`, created as zeros if empty: for backward passes that
    /// accumulate in place (scatter, col2im) without a temporary.
    pub(crate) fn slot(&mut self, v: Var) -> &mut Tensor<T> {
        if self.grads[v.0].is_none() {
            let shape = self.nodes[v.0].value.shape().to_vec();
            let z = self.zeros(&shape);
            self.grads[v.0] = Some(z);
        }
        self.grads[v.0].as_mut().expect("slot was just filled")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    fn t(v: &[f64]) -> Tensor<f64> {
        Tensor::from_shape_vec(vec![v.len()], v.to_vec()).unwrap()
    }

    #[test]
    fn gradients_accumulate_over_every_use() {
        // f = sum(x * x + 3 x) => df/dx = 2x + 3
        let mut tape = Tape::new();
        let x = tape.param(t(&[1.0, -2.0, 0.5]));
        let sq = tape.mul(x, x).unwrap();
        let lin = tape.mul_scalar(x, 3.0);
        let s = tape.add(sq, lin).unwrap();
        let f = tape.sum_all(s);
        tape.backward(f).unwrap();
        assert_eq!(tape.grad(x).unwrap(), &t(&[5.0, -1.0, 4.0]));
    }

    #[test]
    fn constants_get_no_gradient_and_no_op_is_kept_for_them() {
        let mut tape = Tape::new();
        let c = tape.constant(t(&[1.0, 2.0]));
        let p = tape.param(t(&[3.0, 4.0]));
        let cc = tape.exp(c);
        assert!(!tape.requires_grad(cc));
        let y = tape.mul(cc, p).unwrap();
        let s = tape.sum_all(y);
        tape.backward(s).unwrap();
        assert!(tape.grad(c).is_none());
        assert!(tape.grad(p).is_some());
    }

    #[test]
    fn inference_mode_computes_the_same_values_and_refuses_backward() {
        let run = |tape: &mut Tape<f64>| {
            let x = tape.param(array![[0.5, -1.0], [2.0, 0.1]].into_dyn());
            let w = tape.param(array![[1.0, 2.0], [-0.5, 0.3]].into_dyn());
            let h = tape.matmul(x, w).unwrap();
            let h = tape.tanh(h);
            tape.sum_all(h)
        };
        let mut rec = Tape::new();
        let yr = run(&mut rec);
        let mut inf = Tape::inference();
        let yi = run(&mut inf);
        assert_eq!(rec.value(yr), inf.value(yi));
        assert!(!inf.requires_grad(yi), "inference mode records no backward graph");
        assert!(matches!(inf.backward(yi), Err(AutodiffError::Backward(_))));
    }

    #[test]
    fn reset_keeps_allocations_and_gives_identical_results() {
        let mut tape = Tape::new();
        let mut results = Vec::new();
        for _ in 0..3 {
            tape.reset();
            let x = tape.param(Tensor::from_shape_fn(vec![8, 16], |d| (d[0] * 16 + d[1]) as f64 * 0.01));
            let y = tape.square(x);
            let z = tape.sum_all(y);
            tape.backward(z).unwrap();
            results.push((tape.value(z).clone(), tape.grad(x).unwrap().clone()));
            assert_eq!(tape.len(), 3);
        }
        assert!(results.windows(2).all(|w| w[0] == w[1]));
        tape.reset();
        assert!(tape.is_empty());
        assert!(tape.pool.held_of(128) > 0, "buffers of reset values are pooled");
    }

    #[test]
    fn the_pool_does_not_grow_when_each_step_brings_fresh_inputs() {
        let mut tape = Tape::<f64>::new();
        let mut held = Vec::new();
        for _ in 0..6 {
            tape.reset();
            // Two fresh external inputs per step: recycled at the next reset, never drawn.
            let a = tape.param(Tensor::from_elem(vec![3, 5], 0.5));
            let b = tape.constant(Tensor::from_elem(vec![5, 2], 2.0));
            let y = tape.matmul(a, b).unwrap();
            let s = tape.sum_all(y);
            tape.backward(s).unwrap();
            held.push(tape.pool.held());
        }
        assert!(held.windows(2).skip(1).all(|w| w[0] == w[1]), "pool size settles: {held:?}");
        assert!(held[5] <= 8, "only what a step draws is kept: {held:?}");
    }

    #[test]
    fn truncate_keeps_bound_parameters_and_leaf_mut_updates_them() {
        let mut tape = Tape::new();
        let w = tape.param(t(&[1.0, 2.0]));
        let n = tape.len();
        let mut grads = Vec::new();
        for step in 0..2 {
            tape.truncate(n);
            let x = tape.constant(t(&[3.0, 4.0]));
            let y = tape.mul(w, x).unwrap();
            let y = tape.mul(y, w).unwrap();
            let s = tape.sum_all(y);
            tape.backward(s).unwrap();
            assert_eq!(tape.len(), n + 4, "step {step}");
            grads.push(tape.grad(w).unwrap().clone());
            *tape.leaf_mut(w).unwrap() = t(&[0.5, -1.0]);
        }
        // d/dw sum(w^2 x) = 2 w x: first at w = (1, 2), then at the updated w = (0.5, -1).
        assert_eq!(grads, vec![t(&[6.0, 16.0]), t(&[3.0, -8.0])]);
        let x = tape.exp(w);
        assert!(tape.leaf_mut(x).is_err(), "only leaves can be overwritten");
    }

    #[test]
    fn backward_needs_a_scalar_or_a_matching_seed() {
        let mut tape = Tape::new();
        let x = tape.param(t(&[1.0, 2.0]));
        let y = tape.exp(x);
        assert!(matches!(tape.backward(y), Err(AutodiffError::Backward(_))));
        let err = tape.backward_with(y, t(&[1.0])).unwrap_err();
        assert!(err.to_string().contains("[2]") && err.to_string().contains("[1]"), "{err}");
        tape.backward_with(y, t(&[1.0, 1.0])).unwrap();
        assert!((tape.grad(x).unwrap()[1] - 2f64.exp()).abs() < 1e-12);
    }

    #[test]
    fn f32_and_f64_run_the_same_code() {
        fn f<T: Real>() -> (T, Vec<T>) {
            let mut tape = Tape::<T>::new();
            let x = tape.param(Tensor::from_shape_fn(vec![3], |d| T::c(d[0] as f64 * 0.3 - 0.2)));
            let y = tape.sigmoid(x);
            let z = tape.mul(y, x).unwrap();
            let s = tape.sum_all(z);
            tape.backward(s).unwrap();
            (tape.value(s)[[]], tape.grad(x).unwrap().iter().copied().collect())
        }
        let (v32, g32) = f::<f32>();
        let (v64, g64) = f::<f64>();
        assert!((v32 as f64 - v64).abs() < 1e-6);
        for (a, b) in g32.iter().zip(&g64) {
            assert!((*a as f64 - b).abs() < 1e-6);
        }
    }
}
