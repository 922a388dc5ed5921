//! The tape's buffer pool: value, gradient and scratch buffers recycled between steps.
//!
//! ```text
//! Tape::reset / backward --recycle(tensor), recycle_vec(buffer)--> free lists keyed by length
//! ops --zeros(len) / overwritten(len)--> a recycled buffer of exactly that length, or a new one
//! Tape::reset --trim()--> keep per length only as many buffers as the last step drew
//! ```
//!
//! A training loop records the same shapes step after step, so an exact-length match is the
//! common case and no size classes are needed. This is an allocation cache only: which buffer
//! an op gets never changes a value (every op overwrites or zero-fills what it draws).

use std::collections::HashMap;

use super::scalar::Real;
use super::tape::Tensor;

/// Recycled buffers, keyed by exact length. Training steps repeat the same shapes, so an exact
/// match is the common case and keeps the pool trivially simple.
///
/// The pool keeps no more buffers of a length than the last step drew: values that came from
/// outside (a fresh `constant` each step) would otherwise pile up, one more per step.
#[derive(Default)]
pub(crate) struct BufferPool<T> {
    free: HashMap<usize, Vec<Vec<T>>>,
    /// Buffers of each length drawn since the last [`BufferPool::trim`].
    demand: HashMap<usize, usize>,
}

impl<T: Real> BufferPool<T> {
    /// A zero-filled buffer of `len` elements, recycled when one is available.
    pub(crate) fn zeros(&mut self, len: usize) -> Vec<T> {
        *self.demand.entry(len).or_default() += 1;
        match self.free.get_mut(&len).and_then(Vec::pop) {
            Some(mut v) => {
                v.iter_mut().for_each(|x| *x = T::zero());
                v
            }
            None => vec![T::zero(); len],
        }
    }

    /// A buffer of `len` elements whose contents are unspecified: stale values of an earlier
    /// step when one is recycled (zeros when freshly allocated). For outputs the caller
    /// overwrites completely, it saves the zero-filling pass [`BufferPool::zeros`] makes. Unit
    /// tests get NaN-filled buffers instead (recycled or fresh), so an op that leaves an element
    /// unwritten fails its checks rather than reading stale data.
    pub(crate) fn overwritten(&mut self, len: usize) -> Vec<T> {
        *self.demand.entry(len).or_default() += 1;
        let recycled = self.free.get_mut(&len).and_then(Vec::pop);
        // Unit tests hand out NaNs, recycled or fresh, so an op that leaves an element unwritten
        // fails its checks on first use too.
        #[cfg(test)]
        return match recycled {
            Some(mut v) => {
                v.iter_mut().for_each(|x| *x = T::nan());
                v
            }
            None => vec![T::nan(); len],
        };
        #[cfg(not(test))]
        recycled.unwrap_or_else(|| vec![T::zero(); len])
    }

    /// Drops the free buffers beyond what was drawn since the last trim (per length), and
    /// starts counting again.
    pub(crate) fn trim(&mut self) {
        let demand = std::mem::take(&mut self.demand);
        self.free.retain(|len, list| {
            list.truncate(demand.get(len).copied().unwrap_or(0));
            !list.is_empty()
        });
    }

    /// Buffers held for reuse (for tests).
    #[cfg(test)]
    pub(crate) fn held(&self) -> usize {
        self.free.values().map(Vec::len).sum()
    }

    /// Buffers of `len` elements held for reuse (for tests).
    #[cfg(test)]
    pub(crate) fn held_of(&self, len: usize) -> usize {
        self.free.get(&len).map_or(0, Vec::len)
    }

    /// Returns a buffer to the pool.
    pub(crate) fn recycle_vec(&mut self, v: Vec<T>) {
        if !v.is_empty() {
            self.free.entry(v.len()).or_default().push(v);
        }
    }

    /// Returns an array's storage to the pool (if it owns a whole, row-major buffer).
    pub(crate) fn recycle(&mut self, a: Tensor<T>) {
        if a.is_standard_layout() && !a.is_empty() {
            let n = a.len();
            let (v, offset) = a.into_raw_vec_and_offset();
            if v.len() == n && offset.unwrap_or(0) == 0 {
                self.recycle_vec(v);
            }
        }
    }
}
