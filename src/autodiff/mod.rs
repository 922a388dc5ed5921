//! Reverse-mode automatic differentiation (see the module files).
