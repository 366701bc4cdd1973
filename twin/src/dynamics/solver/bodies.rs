//! Shared, unsynchronised access to the bodies for the parallel passes, and the rule that
//! makes it sound.
//!
//! **The slab rule.** The pairs of slab `s` join beads of the bead ranges of slabs `s` and
//! `s + 1` (cyclically), never one bead with itself, and a slab's wall contacts are beads
//! of its own range; the slab count is 1 or even
//! ([`crate::geometry::NeighbourList::check_slab_rule`], checked at every rebuild, in
//! release builds too). So the contacts of two slabs of equal parity touch disjoint sets
//! of beads, and a pass over the even slabs (then the odd ones) may run them on different
//! threads. The inertial lid's contacts share one body and run alone, on one thread (the
//! calling thread, or member 0 of a team while the others wait), after both parities.
//!
//! The checks here are the cheap ones that keep the rule's premises true for each pass:
//! the solver is given exactly the beads its contacts were detected for, and every pass
//! over slabs (every solve, for a team, whose slab count is fixed within it) sees a slab
//! count the rule allows.

use glam::DVec3;

/// Raw access to bead state for the parallel passes over slabs (see the module's slab
/// rule). Pointers that a pass does not use are null.
#[derive(Clone, Copy)]
pub(super) struct BodyPtr {
    pub velocity: *mut DVec3,
    pub spin: *mut DVec3,
    pub position: *mut DVec3,
    /// Per bead: the last sweep (epoch) in which a contact changed its velocity.
    pub stamp: *mut u64,
    /// Per slab: the last sweep in which a contact changed the velocity of a bead of its
    /// range (the largest `stamp` there), so that a later sweep can pass by a slab whose
    /// contacts it would not visit. The pass over slab `s` writes the entries of `s` and
    /// `s + 1` only (its contacts' beads), as the slab rule keeps them to itself.
    pub slab_stamp: *mut u64,
}

// SAFETY: a `BodyPtr` is shared between the threads of one pass over slabs of one parity;
// by the slab rule (module doc) those threads dereference disjoint bead indices, so no
// element is reached from two threads at once, and the pass ends (rayon joins, or the
// team's threads meet at its barrier) before the next pass or any safe access to the slices.
unsafe impl Send for BodyPtr {}
// SAFETY: as for `Send`: shared references to a `BodyPtr` only hand out the pointers,
// whose targets the slab rule keeps disjoint between threads.
unsafe impl Sync for BodyPtr {}

impl BodyPtr {
    /// Pointers for the sweeps: velocities, spins and stamps of `beads` beads (the count
    /// the contacts were detected for; anything else is refused, since contact indices
    /// are dereferenced unchecked), and the stamps of `slab_stamp.len()` slabs.
    pub fn for_solve(
        velocity: &mut [DVec3],
        spin: &mut [DVec3],
        stamp: &mut [u64],
        slab_stamp: &mut [u64],
        beads: usize,
    ) -> BodyPtr {
        assert!(
            velocity.len() == beads && spin.len() == beads && stamp.len() == beads,
            "the solve was given {} velocities, {} spins and {} stamps for {beads} detected beads",
            velocity.len(),
            spin.len(),
            stamp.len()
        );
        BodyPtr {
            velocity: velocity.as_mut_ptr(),
            spin: spin.as_mut_ptr(),
            position: std::ptr::null_mut(),
            stamp: stamp.as_mut_ptr(),
            slab_stamp: slab_stamp.as_mut_ptr(),
        }
    }

    /// Pointers for the projection: positions of `beads` beads (refused otherwise).
    pub fn for_projection(position: &mut [DVec3], beads: usize) -> BodyPtr {
        assert!(
            position.len() == beads,
            "the projection was given {} positions for {beads} detected beads",
            position.len()
        );
        BodyPtr {
            velocity: std::ptr::null_mut(),
            spin: std::ptr::null_mut(),
            position: position.as_mut_ptr(),
            stamp: std::ptr::null_mut(),
            slab_stamp: std::ptr::null_mut(),
        }
    }
}

/// Once per pass over slabs (per solve, for a team), in release builds too: a slab count other than 1 or even
/// would put the neighbouring slabs `0` and `K - 1` in one parity.
#[inline]
pub(super) fn check_parity_rule(slabs: usize) {
    assert!(
        slabs <= 1 || slabs.is_multiple_of(2),
        "{slabs} slabs: a parity pass would sweep neighbouring slabs at once"
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_parity_rule_refuses_odd_slab_counts() {
        for ok in [0, 1, 2, 4, 38] {
            check_parity_rule(ok);
        }
        for bad in [3, 5, 39] {
            assert!(std::panic::catch_unwind(|| check_parity_rule(bad)).is_err());
        }
    }

    #[test]
    fn bodies_of_another_count_than_detected_are_refused() {
        let mut v = vec![DVec3::ZERO; 3];
        let mut w = vec![DVec3::ZERO; 3];
        let mut stamp = vec![0u64; 3];
        let p = BodyPtr::for_solve(&mut v, &mut w, &mut stamp, &mut [0], 3);
        assert!(p.position.is_null() && !p.velocity.is_null());
        let refused = std::panic::catch_unwind(move || {
            let mut v = vec![DVec3::ZERO; 3];
            let mut w = vec![DVec3::ZERO; 3];
            let mut stamp = vec![0u64; 3];
            BodyPtr::for_solve(&mut v, &mut w, &mut stamp, &mut [0], 4);
        });
        assert!(refused.is_err());
        let mut p = vec![DVec3::ZERO; 2];
        assert!(std::panic::catch_unwind(move || {
            BodyPtr::for_projection(&mut p, 3);
        })
        .is_err());
    }
}
