//! Procedural suturing scenes (work in progress, see issue 3).
#![no_std]
extern crate alloc;
