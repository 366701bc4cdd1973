//! Passes over the slabs by parity, the unit every phase of the solve is made of: on the
//! calling thread, or split over a team of threads that stays in one parallel region for
//! the whole solve.
//!
//! A solve is some forty passes (warm start, sixteen or more sweeps of two parities and the
//! lid, restitution), each a few tens of microseconds on the paper scene. Handing every
//! pass to the thread pool cost as much as the work it split (two threads ran no faster
//! than one), so the team's threads instead run the same sequence of passes side by side,
//! each on a fixed share of the slabs, and meet at a [`SpinBarrier`] between parities.
//! Every member computes the same pass results (the reduction reads every member's part
//! in a fixed order), so all take the same decisions: when to stop sweeping, whether a
//! restitution phase follows.
//!
//! Slabs are split by index, never by timing, and a slab's contacts are swept in the same
//! order on any thread, so the numbers are the same for any thread count.

use std::marker::PhantomData;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

use crossbeam_utils::Backoff;

use crate::dynamics::Lid;

use super::bodies::check_parity_rule;
use super::constraints::{SlabContacts, WallContact};

/// (largest impulse change, contacts acted on) of a pass: joined by max and by sum, which
/// give the same result in any order (the sums are counts, exact in `f64`).
pub(super) type PassResult = (f64, f64);

fn join(a: PassResult, b: PassResult) -> PassResult {
    (a.0.max(b.0), a.1 + b.1)
}

/// Runs one pass: `per_slab` on the even slabs, then on the odd slabs, then `on_lid` on
/// the inertial lid's contacts (if the lid is inertial); returns the joined result.
pub(super) trait Passes {
    fn by_parity(
        &mut self,
        per_slab: impl Fn(&mut SlabContacts) -> PassResult + Sync,
        on_lid: impl FnOnce(&mut [WallContact], &mut Lid) -> PassResult,
    ) -> PassResult;
}

/// Every pass on the calling thread, slab after slab.
pub(super) struct Serial<'a> {
    pub slabs: &'a mut [SlabContacts],
    pub lid_contacts: &'a mut [WallContact],
    pub lid: &'a mut Option<Lid>,
}

impl Passes for Serial<'_> {
    fn by_parity(
        &mut self,
        per_slab: impl Fn(&mut SlabContacts) -> PassResult + Sync,
        on_lid: impl FnOnce(&mut [WallContact], &mut Lid) -> PassResult,
    ) -> PassResult {
        check_parity_rule(self.slabs.len());
        let mut total = (0.0, 0.0);
        for parity in 0..2 {
            for slab in self.slabs.iter_mut().skip(parity).step_by(2) {
                total = join(total, per_slab(slab));
            }
        }
        if let Some(lid) = self.lid.as_mut().filter(|l| l.is_inertial()) {
            total = join(total, on_lid(self.lid_contacts, lid));
        }
        total
    }
}

/// What the members of a team share for one solve: the slabs, the lid, a barrier and one
/// result slot per member. It holds the borrows of the slabs and the lid for `'a`.
pub(super) struct Team<'a> {
    slabs: *mut SlabContacts,
    lid_contacts: *mut WallContact,
    lid_contact_count: usize,
    /// The inertial lid, or null: it is reached only by member 0.
    lid: *mut Lid,
    members: usize,
    /// Per parity, where each member's share of that parity's slabs starts (in the
    /// parity's own numbering: slab `parity + 2 k`), and the end: `members + 1` entries.
    shares: [Vec<usize>; 2],
    barrier: SpinBarrier,
    /// Per member, then the lid's: the bits of its part of the current pass's result.
    slots: Vec<[AtomicU64; 2]>,
    borrow: PhantomData<(&'a mut [SlabContacts], &'a mut Lid)>,
}

// SAFETY: the pointers are dereferenced only as the slab rule allows
// (`super::bodies`): between two barriers each member reaches only the slabs of one parity
// that `Member::my_slabs` gives it, disjoint from every other member's, and only member 0
// reaches the lid and its contacts, while the others wait at the barrier. The borrows they
// come from outlive the team (`Team::new` takes them for the solve's duration).
unsafe impl Sync for Team<'_> {}

impl<'a> Team<'a> {
    /// A team of `members` threads over these slabs and this lid, for one solve.
    pub fn new(
        members: usize,
        slabs: &'a mut [SlabContacts],
        lid_contacts: &'a mut [WallContact],
        lid: &'a mut Option<Lid>,
    ) -> Team<'a> {
        // Once for the whole solve: the slab count does not change within it.
        check_parity_rule(slabs.len());
        // Before the pointers are taken: they are the only access to the slabs from here on.
        let shares = [0, 1].map(|parity| shares(slabs, parity, members));
        let lid = lid
            .as_mut()
            .filter(|l| l.is_inertial())
            .map_or(std::ptr::null_mut(), |l| l as *mut Lid);
        Team {
            slabs: slabs.as_mut_ptr(),
            lid_contacts: lid_contacts.as_mut_ptr(),
            lid_contact_count: lid_contacts.len(),
            lid,
            members,
            shares,
            barrier: SpinBarrier::new(members),
            slots: (0..=members)
                .map(|_| [AtomicU64::new(0), AtomicU64::new(0)])
                .collect(),
            borrow: PhantomData,
        }
    }

    /// The team's member `index` (0 is the one that runs the lid's contacts).
    pub fn member(&self, index: usize) -> Member<'_, 'a> {
        assert!(index < self.members, "member {index} of {}", self.members);
        Member { team: self, index }
    }

    fn store(&self, slot: usize, r: PassResult) {
        self.slots[slot][0].store(r.0.to_bits(), Ordering::Relaxed);
        self.slots[slot][1].store(r.1.to_bits(), Ordering::Relaxed);
    }

    fn load(&self, slot: usize) -> PassResult {
        (
            f64::from_bits(self.slots[slot][0].load(Ordering::Relaxed)),
            f64::from_bits(self.slots[slot][1].load(Ordering::Relaxed)),
        )
    }
}

/// Splits the slabs of `parity` into `members` contiguous runs of about equal contact
/// counts (what a pass's work goes with); returns where each run starts, then the end.
/// It depends on the contacts alone, never on timing, so every solve of the same contacts
/// splits the same way.
fn shares(slabs: &[SlabContacts], parity: usize, members: usize) -> Vec<usize> {
    let weights: Vec<usize> = slabs
        .iter()
        .skip(parity)
        .step_by(2)
        .map(|s| s.pairs.len() + s.walls.len() + 1)
        .collect();
    let total: usize = weights.iter().sum();
    let mut starts = Vec::with_capacity(members + 1);
    let mut before = 0;
    let mut k = 0;
    for m in 0..members {
        // Member m starts at the first slab whose middle lies past m / members of the
        // total (in half contacts, so that the sums stay integers).
        while k < weights.len() && (2 * before + weights[k]) * members < 2 * m * total {
            before += weights[k];
            k += 1;
        }
        starts.push(k);
    }
    starts.push(weights.len());
    starts
}

/// One thread's handle on a [`Team`].
pub(super) struct Member<'t, 'a> {
    team: &'t Team<'a>,
    index: usize,
}

impl Member<'_, '_> {
    /// This member's share of the slabs of `parity`: a contiguous run of that parity's
    /// slabs ([`shares`]).
    fn my_slabs(&self, parity: usize) -> impl Iterator<Item = usize> {
        let share = &self.team.shares[parity];
        (share[self.index]..share[self.index + 1]).map(move |k| parity + 2 * k)
    }
}

impl Passes for Member<'_, '_> {
    fn by_parity(
        &mut self,
        per_slab: impl Fn(&mut SlabContacts) -> PassResult + Sync,
        on_lid: impl FnOnce(&mut [WallContact], &mut Lid) -> PassResult,
    ) -> PassResult {
        let t = self.team;
        let mut mine = (0.0, 0.0);
        for parity in 0..2 {
            for s in self.my_slabs(parity) {
                // SAFETY: `my_slabs` gives indices below the slab count, and no other
                // member's share of this parity (see `Team`'s Sync note).
                mine = join(mine, per_slab(unsafe { &mut *t.slabs.add(s) }));
            }
            if parity == 1 {
                t.store(self.index, mine);
            }
            // The other parity's slabs share beads with these; the lid with all of them.
            // After the second, every member's part is written.
            t.barrier.wait();
        }
        if !t.lid.is_null() {
            if self.index == 0 {
                // SAFETY: every member has passed the barrier after the odd slabs and
                // waits at the next one, so member 0 alone reaches the lid, its contacts
                // and their beads (see `Team`'s Sync note).
                let (contacts, lid) = unsafe {
                    (
                        std::slice::from_raw_parts_mut(t.lid_contacts, t.lid_contact_count),
                        &mut *t.lid,
                    )
                };
                t.store(t.members, on_lid(contacts, lid));
            }
            t.barrier.wait();
        }
        // Every member reads every part, in member order, after the barrier that follows
        // their writing; none is rewritten before the first barrier of the next pass.
        let mut total = (0..t.members).fold((0.0, 0.0), |acc, m| join(acc, t.load(m)));
        if !t.lid.is_null() {
            total = join(total, t.load(t.members));
        }
        total
    }
}

/// Whether a solve runs on a [`Team`] or on the calling thread ([`Serial`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Way {
    Serial,
    Team,
}

/// Chooses, solve by solve, the way that has been cheaper per contact. Both give the same
/// numbers bit for bit, so the choice may follow the clock without touching determinism.
/// A team is faster on a machine with a core free for each member, and many times slower
/// on one busier than its cores: its members meet some forty times a solve, and a member
/// the scheduler has taken off its core holds the others at every meeting. The way not
/// chosen is tried on the second solve, then [`TRY_OTHER_EVERY`] solves after each switch,
/// and at twice the interval after each try that confirms the choice (at most
/// [`TRY_OTHER_AT_MOST`]): on a loaded machine a team solve can cost fifty serial ones, so
/// tries must grow rare while the load lasts, and the choice still follows the load.
#[derive(Debug, Clone)]
pub(super) struct Chooser {
    solves: u64,
    /// Per way (serial, team): the wall time per contact of its last few solves.
    recent: [Recent; 2],
    chosen: Way,
    interval: u64,
    next_try: u64,
}

impl Default for Chooser {
    fn default() -> Chooser {
        Chooser {
            solves: 0,
            recent: Default::default(),
            chosen: Way::Team,
            interval: TRY_OTHER_EVERY,
            next_try: TRY_OTHER_EVERY,
        }
    }
}

/// Solves from a switch to the first try of the other way.
pub(super) const TRY_OTHER_EVERY: u64 = 64;

/// The longest interval between tries: a few seconds of solves on the paper scene.
pub(super) const TRY_OTHER_AT_MOST: u64 = 4096;

/// How much cheaper serial solves must have been to be chosen over the team: the team also
/// keeps the pool's threads awake for the stages after the solve, which its timing does
/// not see, and timings a few per cent apart are noise.
const SERIAL_MARGIN: f64 = 1.25;

/// The last [`RECENT`] costs of one way, in seconds per contact.
#[derive(Debug, Clone, Copy, Default)]
struct Recent {
    costs: [f64; RECENT],
    count: usize,
}

const RECENT: usize = 5;

impl Recent {
    fn push(&mut self, cost: f64) {
        self.costs[self.count % RECENT] = cost;
        self.count += 1;
    }

    /// The median of the recent costs: one solve slowed by a chance interruption does not
    /// turn the choice, a change of load within a few solves does.
    fn median(&self) -> Option<f64> {
        let n = self.count.min(RECENT);
        let mut costs = self.costs;
        let costs = &mut costs[..n];
        costs.sort_unstable_by(f64::total_cmp);
        (n > 0).then(|| 0.5 * (costs[(n - 1) / 2] + costs[n / 2]))
    }
}

impl Chooser {
    /// The way of the next solve.
    pub fn next(&mut self) -> Way {
        self.solves += 1;
        let [serial, team] = self.recent.map(|r| r.median());
        let better = match (serial, team) {
            (Some(serial), Some(team)) if serial * SERIAL_MARGIN < team => Way::Serial,
            _ => Way::Team,
        };
        if better != self.chosen {
            self.chosen = better;
            self.interval = TRY_OTHER_EVERY;
            self.next_try = self.solves + TRY_OTHER_EVERY;
        }
        let other = match better {
            Way::Team => Way::Serial,
            Way::Serial => Way::Team,
        };
        if self.solves > 1 && self.recent[other as usize].count == 0 {
            return other;
        }
        if self.solves >= self.next_try {
            self.interval = (2 * self.interval).min(TRY_OTHER_AT_MOST);
            self.next_try = self.solves + self.interval;
            // A try measures the way as the machine is now: its older costs may be from
            // another load, so the try's alone decides.
            self.recent[other as usize] = Recent::default();
            return other;
        }
        better
    }

    /// A solve of `contacts` contacts took `seconds` the `way` it ran.
    pub fn took(&mut self, way: Way, contacts: usize, seconds: f64) {
        self.recent[way as usize].push(seconds / contacts.max(1) as f64);
    }
}

/// A barrier for threads that meet every few microseconds: each waits by spinning, then
/// by yielding its core (a member descheduled by a busy machine is not waited for at full
/// spin), never by sleeping in the kernel, whose wake-up takes longer than a pass.
pub(super) struct SpinBarrier {
    members: usize,
    arrived: AtomicUsize,
    generation: AtomicUsize,
}

impl SpinBarrier {
    pub fn new(members: usize) -> SpinBarrier {
        SpinBarrier {
            members,
            arrived: AtomicUsize::new(0),
            generation: AtomicUsize::new(0),
        }
    }

    /// Returns once all members have called it; what each wrote before is visible to
    /// every member after.
    pub fn wait(&self) {
        let generation = self.generation.load(Ordering::Acquire);
        if self.arrived.fetch_add(1, Ordering::AcqRel) + 1 == self.members {
            // The last to arrive resets the count before it lets the others go, so none
            // can arrive at the next barrier before the reset.
            self.arrived.store(0, Ordering::Relaxed);
            self.generation.fetch_add(1, Ordering::Release);
        } else {
            let backoff = Backoff::new();
            while self.generation.load(Ordering::Acquire) == generation {
                backoff.snooze();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Slabs whose only contact carries its slab index in `lambda`, so a pass can tell
    /// which slabs it reached.
    fn slabs(count: usize) -> Vec<SlabContacts> {
        (0..count)
            .map(|s| {
                let mut slab = SlabContacts::default();
                let mut c = super::super::testing::pair(0, 1, glam::DVec3::X);
                c.lambda = s as f64;
                slab.push_pair(c);
                slab
            })
            .collect()
    }

    /// Marks each slab it reaches (`lambda` += 1000) and returns (its index, 1).
    fn mark(slab: &mut SlabContacts) -> PassResult {
        let c = &mut slab.pairs[0];
        let index = c.lambda % 1000.0;
        c.lambda += 1000.0;
        (index, 1.0)
    }

    #[test]
    fn members_share_out_every_slab_of_a_parity_once() {
        for (count, members) in [(2, 2), (8, 2), (10, 3), (38, 2), (4, 7)] {
            let mut slabs = slabs(count);
            let mut lid = None;
            let team = Team::new(members, &mut slabs, &mut [], &mut lid);
            let mut reached = vec![0usize; count];
            for m in 0..members {
                for parity in 0..2 {
                    for s in team.member(m).my_slabs(parity) {
                        assert_eq!(s % 2, parity);
                        reached[s] += 1;
                    }
                }
            }
            assert!(
                reached.iter().all(|&r| r == 1),
                "{count} slabs, {members} members: {reached:?}"
            );
        }
    }

    #[test]
    fn shares_follow_the_contact_counts() {
        // Slabs of parity 0 with 1, 1, 1, 9 contacts (+1 each): the last alone is half.
        let mut slabs = slabs(8);
        for _ in 0..8 {
            let c = slabs[6].pairs[0];
            slabs[6].push_pair(c);
        }
        assert_eq!(shares(&slabs, 0, 2), vec![0, 3, 4]);
        // Equal slabs split evenly; more members than slabs leave some without.
        assert_eq!(shares(&slabs, 1, 2), vec![0, 2, 4]);
        assert_eq!(shares(&slabs, 1, 6), vec![0, 1, 1, 2, 3, 3, 4]);
    }

    #[test]
    fn a_team_pass_gives_every_member_the_serial_result() {
        let count = 12;
        let mut serial_slabs = slabs(count);
        let mut no_lid = None;
        let serial = Serial {
            slabs: &mut serial_slabs,
            lid_contacts: &mut [],
            lid: &mut no_lid,
        }
        .by_parity(mark, |_, _| unreachable!());
        assert_eq!(serial, ((count - 1) as f64, count as f64));
        let members = 3;
        let mut team_slabs = slabs(count);
        let team = Team::new(members, &mut team_slabs, &mut [], &mut no_lid);
        let results: Vec<PassResult> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..members)
                .map(|m| {
                    let team = &team;
                    scope.spawn(move || {
                        let mut member = team.member(m);
                        // Two passes back to back: the slots are reused safely.
                        let first = member.by_parity(mark, |_, _| unreachable!());
                        let second = member.by_parity(mark, |_, _| unreachable!());
                        assert_eq!(first, second);
                        first
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        assert!(results.iter().all(|&r| r == serial), "{results:?}");
        drop(team);
        // Each slab reached exactly twice (two passes).
        for (s, slab) in team_slabs.iter().enumerate() {
            assert_eq!(slab.pairs[0].lambda, s as f64 + 2000.0);
        }
    }

    /// Runs `solves` solves in which a team solve costs `team` and a serial one `serial`;
    /// returns the solves (numbered from 1) that ran the other way than `usual`.
    fn run(chooser: &mut Chooser, solves: u64, team: f64, serial: f64, usual: Way) -> Vec<u64> {
        let start = chooser.solves;
        (1..=solves)
            .filter(|_| {
                let way = chooser.next();
                chooser.took(way, 10, if way == Way::Team { team } else { serial });
                way != usual
            })
            .map(|k| start + k)
            .collect()
    }

    #[test]
    fn the_chooser_keeps_the_cheaper_way_and_tries_the_other_ever_less_often() {
        let mut chooser = Chooser::default();
        // The team costs 1 s per contact, a serial solve 3: the team is kept, and serial
        // solves are tried on the second solve, then at doubling intervals.
        let serial = run(&mut chooser, 1000, 10.0, 30.0, Way::Team);
        assert_eq!(
            serial,
            [2, 64, 64 + 128, 64 + 128 + 256, 64 + 128 + 256 + 512]
        );
        // The machine fills up: the team now costs 8 s per contact. Once most of its
        // recent solves cost that (three solves), solves run serially from the next one,
        // and the team is tried 64 solves after the switch, then at doubling intervals.
        let team = run(&mut chooser, 1000, 80.0, 30.0, Way::Serial);
        let switch = 1004;
        let tries = [switch + 64, switch + 64 + 128, switch + 64 + 128 + 256];
        assert_eq!(
            team,
            [
                1001,
                1002,
                1003,
                tries[0],
                tries[1],
                tries[2],
                tries[2] + 512
            ]
        );
        // Quiet again: the next try of the team (1024 solves after the last) finds it
        // cheaper, and from then on it is chosen, but for the serial tries.
        let serial = run(&mut chooser, 2000, 10.0, 30.0, Way::Team);
        let back = tries[2] + 512 + 1024;
        let tries = [
            back + 1 + 64,
            back + 1 + 64 + 128,
            back + 1 + 64 + 128 + 256,
        ];
        let expected: Vec<u64> = (2001..back).chain(tries).chain([tries[2] + 512]).collect();
        assert_eq!(serial, expected);
    }

    #[test]
    fn one_slow_solve_does_not_turn_the_choice() {
        let mut chooser = Chooser::default();
        for solve in 0..4 * TRY_OTHER_EVERY {
            let way = chooser.next();
            // The team at 0.7 of a serial solve's cost, but for one solve in 30 that a
            // chance interruption makes ten times slower; serial solves within 20 %.
            let team = if solve % 30 == 7 { 7.0 } else { 0.7 };
            let serial = if solve % 2 == 0 { 1.0 } else { 1.2 };
            chooser.took(way, 1, if way == Way::Team { team } else { serial });
            if ![1, 63, 191, 447].contains(&solve) {
                assert_eq!(way, Way::Team, "solve {solve}");
            }
        }
    }

    #[test]
    fn the_barrier_holds_every_member_until_all_arrive() {
        let members = 4;
        let barrier = SpinBarrier::new(members);
        let arrived = AtomicUsize::new(0);
        std::thread::scope(|scope| {
            for _ in 0..members {
                scope.spawn(|| {
                    for round in 1..=100 {
                        arrived.fetch_add(1, Ordering::SeqCst);
                        barrier.wait();
                        // Nobody passes before all of this round arrived.
                        assert!(arrived.load(Ordering::SeqCst) >= round * members);
                        barrier.wait();
                    }
                });
            }
        });
        assert_eq!(arrived.into_inner(), 100 * members);
    }
}
