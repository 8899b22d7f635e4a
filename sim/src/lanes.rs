//! The contact law over eight contacts at once (AVX-512, or AVX2 as two halves of four), for the
//! common case: Hertz–Mindlin with or without JKR or `sjkr` cohesion and type A rolling, between
//! two dynamic particles (`law`) or a particle and a wall surface (`wall_law`). Each lane makes
//! exactly the scalar law's operations in the scalar law's order (`contact::hertz_mindlin` and the
//! pair kernel or `boundary::particle_side` around it; no fused multiply–add, and the same NaN and
//! signed-zero behaviour of `max`), so a lane gives the scalar law's bits on either instruction
//! set. The callers gather the lanes and add their contributions in their own order, so the sums
//! are unchanged too. Its eight-lane helpers (`x86`) also serve the bond step
//! ([`crate::bond_lanes`]).

use crate::contact::{ContactOptions, HistoryUpdate, SlidingConvention};
use crate::material::PairParams;

/// Contacts per batch.
pub(crate) const LANES: usize = 8;

/// Eight lanes of one quantity.
pub(crate) type L = [f64; LANES];
/// Eight lanes of a vector (x, y, z).
pub(crate) type L3 = [L; 3];

/// What the law reads per lane, filled by the pair loop.
#[derive(Default)]
pub(crate) struct Batch {
    /// Separation b − a (m), shortest image.
    pub(crate) d: L3,
    /// Its square (m²).
    pub(crate) dist2: L,
    pub(crate) ri: L,
    pub(crate) rj: L,
    pub(crate) inv_mi: L,
    pub(crate) inv_mj: L,
    pub(crate) vi: L3,
    pub(crate) vj: L3,
    pub(crate) wi: L3,
    pub(crate) wj: L3,
    /// Tangential spring before the step.
    pub(crate) shear: L3,
    /// ∛R* of the pair (read for a JKR pair only).
    pub(crate) r3: L,
}

/// What the law gives per lane.
#[derive(Default)]
pub(crate) struct Out {
    /// Bit l set when lane l is in contact (the other fields are meaningless elsewhere).
    pub(crate) contact: u8,
    pub(crate) f_a: L3,
    pub(crate) t_a: L3,
    pub(crate) t_b: L3,
    pub(crate) roll_a: L,
    pub(crate) roll_b: L,
    /// Tangential spring after the step.
    pub(crate) shear: L3,
}

/// What the wall law reads per lane ([`x86`]'s `wall_law`): a particle's contact with a surface,
/// as `boundary::particle_side` builds it.
#[derive(Default)]
pub(crate) struct WallBatch {
    /// Bit l set for the lanes filled.
    pub(crate) live: u8,
    /// Unit normal from the particle towards the surface.
    pub(crate) n: L3,
    /// Overlap (m), the particle's radius (R*), its ∛R (read for a JKR pair), its mass.
    pub(crate) overlap: L,
    pub(crate) r: L,
    pub(crate) r3: L,
    pub(crate) m_eff: L,
    /// Contact point velocity of the particle minus the surface's.
    pub(crate) vrel: L3,
    /// The `sjkr` disc area (read when the pair has a cohesion energy density).
    pub(crate) area: L,
    /// Centre–surface distance (m), the torque arm.
    pub(crate) arm: L,
    /// Tangential spring before the step.
    pub(crate) shear: L3,
}

/// The instruction set the eight-lane code runs with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Isa {
    /// One 512-bit register per quantity (AVX-512F).
    Avx512,
    /// Two 256-bit registers per quantity (AVX2; CPUs without AVX-512, most laptops among them).
    Avx2,
}

/// Whether this CPU runs `isa`'s eight-lane code.
fn runs(isa: Isa) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        match isa {
            Isa::Avx512 => std::is_x86_feature_detected!("avx512f") && crate::isa::has_avx2(),
            Isa::Avx2 => crate::isa::has_avx2(),
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = isa;
        false
    }
}

/// The widest eight-lane code this CPU runs, if any.
pub(crate) fn available() -> Option<Isa> {
    [Isa::Avx512, Isa::Avx2].into_iter().find(|&isa| runs(isa))
}

/// Every eight-lane code this CPU runs (tests compare each with the scalar code).
#[cfg(test)]
pub(crate) fn supported() -> Vec<Isa> {
    [Isa::Avx512, Isa::Avx2].into_iter().filter(|&isa| runs(isa)).collect()
}

/// A test's choice of code for one caller of the lanes: the CPU's widest, the scalar code, or one
/// instruction set.
#[cfg(test)]
pub(crate) struct TestChoice(std::sync::atomic::AtomicU8);

/// Holds a [`TestChoice`] until dropped (also by a failing assertion), then restores the CPU's
/// widest.
#[cfg(test)]
pub(crate) struct Chosen<'a>(&'a TestChoice);

#[cfg(test)]
impl Drop for Chosen<'_> {
    fn drop(&mut self) {
        self.0 .0.store(0, std::sync::atomic::Ordering::Relaxed);
    }
}

#[cfg(test)]
impl TestChoice {
    /// The CPU's widest.
    pub(crate) const fn new() -> Self {
        TestChoice(std::sync::atomic::AtomicU8::new(0))
    }

    /// Asks for `isa` (`None`: the scalar code) while the guard lives; an instruction set this CPU
    /// does not run is refused (its code would fault).
    pub(crate) fn set(&self, isa: Option<Isa>) -> Chosen<'_> {
        assert!(isa.is_none_or(runs), "{isa:?} does not run on this CPU");
        let v = match isa {
            None => 1,
            Some(Isa::Avx2) => 2,
            Some(Isa::Avx512) => 3,
        };
        self.0.store(v, std::sync::atomic::Ordering::Relaxed);
        Chosen(self)
    }

    /// The code to run: the test's choice, else [`available`].
    pub(crate) fn get(&self) -> Option<Isa> {
        match self.0.load(std::sync::atomic::Ordering::Relaxed) {
            1 => None,
            2 => Some(Isa::Avx2),
            3 => Some(Isa::Avx512),
            _ => available(),
        }
    }
}

/// Per-instruction-set counters of batches (tests check that each forced set really ran).
#[cfg(test)]
pub(crate) struct PerIsa([std::sync::atomic::AtomicUsize; 2]);

#[cfg(test)]
impl PerIsa {
    pub(crate) const fn new() -> Self {
        PerIsa([
            std::sync::atomic::AtomicUsize::new(0),
            std::sync::atomic::AtomicUsize::new(0),
        ])
    }

    fn slot(&self, isa: Isa) -> &std::sync::atomic::AtomicUsize {
        &self.0[match isa {
            Isa::Avx512 => 0,
            Isa::Avx2 => 1,
        }]
    }

    /// Counts `n` for `isa`.
    pub(crate) fn add(&self, isa: Isa, n: usize) {
        self.slot(isa).fetch_add(n, std::sync::atomic::Ordering::Relaxed);
    }

    /// The count so far for `isa`.
    pub(crate) fn get(&self, isa: Isa) -> usize {
        self.slot(isa).load(std::sync::atomic::Ordering::Relaxed)
    }
}

/// A test of eight-lane code against the scalar code: each case runs once on the scalar code and
/// once forced onto each instruction set this CPU runs, and must give the scalar code's bits;
/// `N` batch counters show that each forced set really ran.
#[cfg(test)]
pub(crate) struct AgainstScalar<'a, const N: usize> {
    choice: &'a TestChoice,
    counters: [&'a PerIsa; N],
    isas: Vec<Isa>,
    /// Per instruction set, how much each counter grew over its forced runs.
    counts: Vec<[usize; N]>,
}

#[cfg(test)]
impl<'a, const N: usize> AgainstScalar<'a, N> {
    /// Checks the caller of the lanes that `choice` steers, counting its batches in `counters`.
    pub(crate) fn new(choice: &'a TestChoice, counters: [&'a PerIsa; N]) -> Self {
        let isas = supported();
        let counts = vec![[0; N]; isas.len()];
        AgainstScalar {
            choice,
            counters,
            isas,
            counts,
        }
    }

    /// Runs `run` on the scalar code, then on each instruction set, and asserts each result is
    /// the scalar one; `case` names the case in the failure.
    pub(crate) fn check<T: PartialEq>(&mut self, case: &str, mut run: impl FnMut() -> T) {
        let scalar = {
            let _scalar = self.choice.set(None);
            run()
        };
        for (&isa, counts) in self.isas.iter().zip(&mut self.counts) {
            let _forced = self.choice.set(Some(isa));
            let before = self.counters.map(|c| c.get(isa));
            let lanes = run();
            for ((n, c), b) in counts.iter_mut().zip(self.counters).zip(before) {
                *n += c.get(isa) - b;
            }
            assert!(scalar == lanes, "{case}, {isa:?}: the eight-lane code differs");
        }
    }

    /// [`check`](Self::check) for each contact model — (sliding, history, μs, sjkr energy
    /// density, JKR γ) — and thread count 1 and 2: `run(contact, μs, sjkr, γ, threads)`.
    pub(crate) fn check_contact_models<T: PartialEq>(
        &mut self,
        models: impl IntoIterator<Item = (SlidingConvention, HistoryUpdate, f64, f64, f64)>,
        run: impl Fn(ContactOptions, f64, f64, f64, usize) -> T,
    ) {
        for (sliding, history, mu_s, sjkr, gamma) in models {
            let contact = ContactOptions {
                sliding,
                history,
                ..ContactOptions::default()
            };
            for threads in [1, 2] {
                self.check(
                    &format!("{sliding:?} {history:?} μs {mu_s} sjkr {sjkr} γ {gamma}, {threads} threads"),
                    || run(contact, mu_s, sjkr, gamma, threads),
                );
            }
        }
    }

    /// Prints the counts under `what` and asserts every counter grew on every instruction set.
    /// Another test may add to the CPU's widest set's count, never to a narrower one's.
    pub(crate) fn assert_each_ran(&self, what: &str) {
        eprintln!("{what}, by instruction set {:?}: {:?}", self.isas, self.counts);
        assert!(self.counts.iter().flatten().all(|&n| n > 0));
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) mod x86 {
    //! The eight-lane helpers and law, once per instruction set: each module below defines the
    //! primitives (`V`, eight lanes of f64; `M`, eight lane bits; arithmetic, comparisons, `pick`)
    //! and `eight_lane_code` builds the rest on them, compiled for that set.

    /// `contact::hertz_mindlin` per lane (without the normal-force clip), for the lanes of
    /// `contact`: unit normal `n`, overlap, R*, ∛R* (read for a JKR pair), m*, relative contact
    /// velocity, the spring before the step and the `sjkr` disc area (read when the pair has a
    /// cohesion energy density); a `Law`. A macro, expanded into each law: as a function LLVM
    /// would not inline, its call cost the pair law ~15 % (its vectors passed through memory).
    macro_rules! hertz_mindlin {
        ($p:expr, $o:expr, $dt:expr, $n:expr, $overlap:expr, $r_eff:expr, $r3:expr, $m_eff:expr, $vrel:expr, $shear:expr, $area:expr, $contact:expr $(,)?) => {{
            let (p, o, dt): (&PairParams, &ContactOptions, f64) = ($p, $o, $dt);
            let (n, overlap, r_eff, r3, m_eff, vrel, shear, area) =
                ($n, $overlap, $r_eff, $r3, $m_eff, $vrel, $shear, $area);
            let mut contact = $contact;
            let zero = splat(0.0);
            // JKR or Hertz.
            let (f_el, sn, st, offset) = if p.gamma != 0.0 {
                contact &= !lt(overlap, mul(splat(p.jkr_cutoff_unit), r3));
                let xm = mul(splat(p.jkr_xm_unit), r3);
                let (a, no_root) = jkr_radius(overlap, r_eff, splat(p.jkr_c), xm, contact);
                contact &= !no_root;
                let f = add(
                    mul(mul(splat(p.jkr_f_unit), a), sqrt(a)),
                    div(mul(mul(mul(splat(4.0 * p.e_eff), a), a), a), mul(splat(3.0), r_eff)),
                );
                (
                    f,
                    mul(splat(2.0 * p.e_eff), a),
                    mul(splat(8.0 * p.g_eff), a),
                    mul(splat(3.0 * core::f64::consts::PI * p.gamma), r_eff),
                )
            } else {
                contact &= gt(overlap, zero);
                let sq = sqrt(mul(r_eff, overlap));
                let sn = mul(splat(2.0 * p.e_eff), sq);
                (
                    mul(mul(splat(2.0 / 3.0), sn), overlap),
                    sn,
                    mul(splat(8.0 * p.g_eff), sq),
                    zero,
                )
            };
            let un = dot(vrel, n);
            let finite_m = lt(abs(m_eff), splat(f64::INFINITY));
            let gn = pick(finite_m, zero, mul(splat(p.damping), sqrt(mul(sn, m_eff))));
            let mut f = add(f_el, mul(gn, un));
            let friction_normal = abs(add(f, offset));
            if p.cohesion_k > 0.0 {
                // After damping and outside the Coulomb limit, only while overlapping (a JKR
                // pair also acts across a gap).
                f = pick(gt(overlap, zero), f, sub(f, mul(splat(p.cohesion_k), area)));
            }

            // Tangential spring in the current tangent plane, then accumulated.
            let vt = sub3(vrel, scale(n, un));
            let v = shear;
            let mut s = sub3(v, scale(n, dot(v, n)));
            if o.history == HistoryUpdate::Rotate {
                let (l_new, l_old) = (dot(s, s), dot(v, v));
                let grow = gt(l_new, zero);
                s = pick3(grow, s, scale(s, sqrt(div(l_old, l_new))));
            }
            s = add3(s, scale(vt, splat(dt)));
            let ft_el = scale(s, mul(st, splat(-1.0)));
            let gt_damp = mul(gn, splat(p.damping_t_ratio));
            let ft_damp = scale(vt, mul(gt_damp, splat(-1.0)));
            let limit = mul(splat(p.mu_s), friction_normal);
            // The Coulomb-limited branch (two divisions and a root) only when a contact lane slides:
            // in a resting bed most batches have none.
            let (stick, m2) = match o.sliding {
                SlidingConvention::Liggghts => (add3(ft_el, ft_damp), dot(ft_el, ft_el)),
                SlidingConvention::DemEngine => {
                    let trial = add3(ft_el, ft_damp);
                    (trial, dot(trial, trial))
                }
            };
            let slide = gt(m2, mul(limit, limit));
            let mut ft = stick;
            let z3 = V3 {
                x: zero,
                y: zero,
                z: zero,
            };
            if slide & contact != 0 {
                let spring = gt(st, zero);
                let inv_st = div(splat(-1.0), st);
                let (capped, back) = match o.sliding {
                    SlidingConvention::Liggghts => {
                        let capped = scale(ft_el, div(limit, sqrt(m2)));
                        (capped, pick3(spring, z3, scale(capped, inv_st)))
                    }
                    SlidingConvention::DemEngine => {
                        let capped = scale(stick, div(limit, sqrt(m2)));
                        (capped, pick3(spring, z3, scale(sub3(capped, ft_damp), inv_st)))
                    }
                };
                ft = pick3(slide, ft, capped);
                s = pick3(slide, s, back);
            }
            // No friction (μs = 0 or no repulsive load): no tangential force, no spring.
            let none = le(limit, zero);
            ft = pick3(none, ft, z3);
            s = pick3(none, s, z3);
            Law {
                contact,
                force: sub3(ft, scale(n, f)),
                ft,
                friction_normal,
                shear: s,
            }
        }};
    }

    /// The vector helpers and the law on a module's primitives, each function compiled with
    /// `$feat`.
    macro_rules! eight_lane_code {
        ($feat:literal) => {
            /// Eight lanes of a vector's x, y and z.
            #[derive(Clone, Copy)]
            pub(crate) struct V3 {
                pub(crate) x: V,
                pub(crate) y: V,
                pub(crate) z: V,
            }

            #[target_feature(enable = $feat)]
            pub(crate) fn load3(a: &L3) -> V3 {
                V3 {
                    x: load(&a[0]),
                    y: load(&a[1]),
                    z: load(&a[2]),
                }
            }
            #[target_feature(enable = $feat)]
            pub(crate) fn store3(v: V3, a: &mut L3) {
                store(v.x, &mut a[0]);
                store(v.y, &mut a[1]);
                store(v.z, &mut a[2]);
            }
            #[target_feature(enable = $feat)]
            pub(crate) fn add3(a: V3, b: V3) -> V3 {
                V3 {
                    x: add(a.x, b.x),
                    y: add(a.y, b.y),
                    z: add(a.z, b.z),
                }
            }
            #[target_feature(enable = $feat)]
            pub(crate) fn sub3(a: V3, b: V3) -> V3 {
                V3 {
                    x: sub(a.x, b.x),
                    y: sub(a.y, b.y),
                    z: sub(a.z, b.z),
                }
            }
            /// `a * s` as `Vec3 * f64`.
            #[target_feature(enable = $feat)]
            pub(crate) fn scale(a: V3, s: V) -> V3 {
                V3 {
                    x: mul(a.x, s),
                    y: mul(a.y, s),
                    z: mul(a.z, s),
                }
            }
            /// `Vec3::dot`: x·x′ + y·y′ + z·z′, left to right.
            #[target_feature(enable = $feat)]
            pub(crate) fn dot(a: V3, b: V3) -> V {
                add(add(mul(a.x, b.x), mul(a.y, b.y)), mul(a.z, b.z))
            }
            /// `Vec3::cross`.
            #[target_feature(enable = $feat)]
            pub(crate) fn cross(a: V3, b: V3) -> V3 {
                V3 {
                    x: sub(mul(a.y, b.z), mul(a.z, b.y)),
                    y: sub(mul(a.z, b.x), mul(a.x, b.z)),
                    z: sub(mul(a.x, b.y), mul(a.y, b.x)),
                }
            }
            #[target_feature(enable = $feat)]
            pub(crate) fn pick3(m: M, a: V3, b: V3) -> V3 {
                V3 {
                    x: pick(m, a.x, b.x),
                    y: pick(m, a.y, b.y),
                    z: pick(m, a.z, b.z),
                }
            }

            /// `contact::jkr_radius_solve` per lane: the contact radius a at `overlap` (lanes of
            /// `active` only, each stopping where the scalar solve stops), and the lanes without a root.
            #[target_feature(enable = $feat)]
            fn jkr_radius(overlap: V, r_eff: V, c: V, xm: V, active: M) -> (V, M) {
                let zero = splat(0.0);
                let inv_r = div(splat(1.0), r_eff);
                let g = |x: V| sub(sub(mul(mul(mul(mul(x, x), x), x), inv_r), mul(c, x)), overlap);
                let no_root = gt(g(xm), zero);
                let mut x = max(
                    sqrt(sqrt(mul(mul(splat(2.0), r_eff), max(overlap, zero)))),
                    mul(splat(2.0), xm),
                );
                for _ in 0..2 {
                    let y = sqrt(sqrt(max(mul(r_eff, add(overlap, mul(c, x))), zero)));
                    let take = ge(y, xm) & le(y, x);
                    x = pick(take, x, y);
                }
                let mut run = active & !no_root;
                for _ in 0..100 {
                    if run == 0 {
                        break;
                    }
                    let gx = g(x);
                    let dg = sub(mul(mul(mul(mul(splat(4.0), x), x), x), inv_r), c);
                    run &= !le(dg, zero);
                    let step = div(gx, dg);
                    x = pick(run, x, sub(x, step));
                    run &= !le(abs(step), mul(splat(1e-15), x));
                }
                let x = max(x, xm);
                (mul(x, x), no_root)
            }

            /// What `hertz_mindlin!` gives per lane.
            pub(crate) struct Law {
                /// The lanes in contact.
                pub(crate) contact: M,
                /// Total force on the first body.
                pub(crate) force: V3,
                /// Its tangential part.
                pub(crate) ft: V3,
                /// |net normal force + JKR offset|, the Coulomb and rolling load.
                pub(crate) friction_normal: V,
                /// Tangential spring after the step.
                pub(crate) shear: V3,
            }

            /// The contact law of the eight lanes of `b` for pair parameters `p`, options `o` (without
            /// the normal-force clip) and step `dt`.
            #[target_feature(enable = $feat)]
            pub(crate) fn law(p: &PairParams, o: &ContactOptions, dt: f64, b: &Batch, out: &mut Out) {
                let zero = splat(0.0);
                let jkr = p.gamma != 0.0;
                let (ri, rj) = (load(&b.ri), load(&b.rj));
                let dist2 = load(&b.dist2);
                let sum = add(ri, rj);
                // JKR: R* by its own division, the reach widened by the cut-off gap.
                let (r_jkr, r3, cut) = if jkr {
                    let r3 = load(&b.r3);
                    (div(mul(ri, rj), sum), r3, mul(splat(p.jkr_cutoff_unit), r3))
                } else {
                    (zero, zero, zero)
                };
                let reach = if jkr { sub(sum, cut) } else { sum };
                // In reach (a NaN distance is not), not coincident.
                let contact = lt(dist2, mul(reach, reach)) & ne(dist2, zero);
                let dist = sqrt(dist2);
                let inv_m = add(load(&b.inv_mi), load(&b.inv_mj));
                // 1/dist, R* and m* from one division (both bodies dynamic: the caller checked).
                let q = div(splat(1.0), mul(mul(dist, sum), inv_m));
                let inv_dist = mul(mul(q, sum), inv_m);
                let r_eff = if jkr {
                    r_jkr
                } else {
                    mul(mul(ri, rj), mul(mul(q, dist), inv_m))
                };
                let m_eff = mul(mul(q, dist), sum);
                let n = scale(load3(&b.d), inv_dist);
                let overlap = sub(sum, dist);
                let half = mul(splat(0.5), overlap);
                let (arm_i, arm_j) = (sub(ri, half), sub(rj, half));
                let vi = add3(load3(&b.vi), cross(load3(&b.wi), scale(n, arm_i)));
                let vj = add3(
                    load3(&b.vj),
                    cross(load3(&b.wj), scale(n, mul(arm_j, splat(-1.0)))),
                );
                let vrel = sub3(vi, vj);
                // contact::sjkr_area(ri, rj, dist, inv_dist).
                let area = if p.cohesion_k > 0.0 {
                    let a = mul(
                        mul(
                            mul(sub(add(ri, rj), dist), sub(add(dist, ri), rj)),
                            add(sub(dist, ri), rj),
                        ),
                        add(add(dist, ri), rj),
                    );
                    max(
                        mul(
                            mul(splat(0.25 * core::f64::consts::PI), a),
                            mul(inv_dist, inv_dist),
                        ),
                        zero,
                    )
                } else {
                    zero
                };
                let law = hertz_mindlin!(
                    p,
                    o,
                    dt,
                    n,
                    overlap,
                    r_eff,
                    r3,
                    m_eff,
                    vrel,
                    load3(&b.shear),
                    area,
                    contact
                );
                let tf = cross(n, law.ft);
                let roll = mul(splat(p.mu_r), law.friction_normal);
                out.contact = law.contact;
                store3(law.force, &mut out.f_a);
                store3(scale(tf, arm_i), &mut out.t_a);
                store3(scale(tf, arm_j), &mut out.t_b);
                store(mul(roll, arm_i), &mut out.roll_a);
                store(mul(roll, arm_j), &mut out.roll_b);
                store3(law.shear, &mut out.shear);
            }

            /// The particle side of the contact law of the lanes of `b.live` against walls
            /// (`boundary::particle_side` with type A rolling): the force on the particle into
            /// `f_a`, n × Ft · arm into `t_a`, μr Fn arm into `roll_a`, the spring into `shear`.
            #[target_feature(enable = $feat)]
            pub(crate) fn wall_law(p: &PairParams, o: &ContactOptions, dt: f64, b: &WallBatch, out: &mut Out) {
                let n = load3(&b.n);
                let arm = load(&b.arm);
                let law = hertz_mindlin!(
                    p,
                    o,
                    dt,
                    n,
                    load(&b.overlap),
                    load(&b.r),
                    load(&b.r3),
                    load(&b.m_eff),
                    load3(&b.vrel),
                    load3(&b.shear),
                    load(&b.area),
                    b.live,
                );
                out.contact = law.contact;
                store3(law.force, &mut out.f_a);
                store3(scale(cross(n, law.ft), arm), &mut out.t_a);
                store(mul(mul(splat(p.mu_r), law.friction_normal), arm), &mut out.roll_a);
                store3(law.shear, &mut out.shear);
            }
        };
    }

    /// AVX-512F: one register per quantity, lane bits in a mask register.
    pub(crate) mod avx512 {
        use super::super::*;
        use core::arch::x86_64::*;

        pub(crate) type V = __m512d;
        pub(crate) type M = __mmask8;

        #[target_feature(enable = "avx512f")]
        pub(crate) fn splat(a: f64) -> V {
            _mm512_set1_pd(a)
        }
        #[target_feature(enable = "avx512f")]
        pub(crate) fn load(a: &L) -> V {
            // SAFETY: `a` is eight f64 (unaligned loads are allowed).
            unsafe { _mm512_loadu_pd(a.as_ptr()) }
        }
        #[target_feature(enable = "avx512f")]
        pub(crate) fn store(v: V, a: &mut L) {
            // SAFETY: `a` is eight f64.
            unsafe { _mm512_storeu_pd(a.as_mut_ptr(), v) }
        }
        #[target_feature(enable = "avx512f")]
        pub(crate) fn add(a: V, b: V) -> V {
            _mm512_add_pd(a, b)
        }
        #[target_feature(enable = "avx512f")]
        pub(crate) fn sub(a: V, b: V) -> V {
            _mm512_sub_pd(a, b)
        }
        #[target_feature(enable = "avx512f")]
        pub(crate) fn mul(a: V, b: V) -> V {
            _mm512_mul_pd(a, b)
        }
        #[target_feature(enable = "avx512f")]
        pub(crate) fn div(a: V, b: V) -> V {
            _mm512_div_pd(a, b)
        }
        #[target_feature(enable = "avx512f")]
        pub(crate) fn sqrt(a: V) -> V {
            _mm512_sqrt_pd(a)
        }
        /// `maxpd`: `a` where `a > b`, else `b` (so `b` for a NaN or two zeros). The scalar law's
        /// `f64::max` agrees wherever it is used: against the constant 0 (compiled as `maxsd`),
        /// and against x_m, where the two could differ only for a NaN or zero second operand,
        /// and x_m is positive and finite.
        #[target_feature(enable = "avx512f")]
        pub(crate) fn max(a: V, b: V) -> V {
            _mm512_max_pd(a, b)
        }
        /// The sign bit cleared.
        #[target_feature(enable = "avx512f")]
        pub(crate) fn abs(a: V) -> V {
            _mm512_abs_pd(a)
        }
        /// `a` where `m` is clear, `b` where it is set.
        #[target_feature(enable = "avx512f")]
        pub(crate) fn pick(m: M, a: V, b: V) -> V {
            _mm512_mask_blend_pd(m, a, b)
        }
        #[target_feature(enable = "avx512f")]
        pub(crate) fn lt(a: V, b: V) -> M {
            _mm512_cmp_pd_mask::<_CMP_LT_OQ>(a, b)
        }
        #[target_feature(enable = "avx512f")]
        pub(crate) fn le(a: V, b: V) -> M {
            _mm512_cmp_pd_mask::<_CMP_LE_OQ>(a, b)
        }
        #[target_feature(enable = "avx512f")]
        pub(crate) fn gt(a: V, b: V) -> M {
            _mm512_cmp_pd_mask::<_CMP_GT_OQ>(a, b)
        }
        #[target_feature(enable = "avx512f")]
        pub(crate) fn ge(a: V, b: V) -> M {
            _mm512_cmp_pd_mask::<_CMP_GE_OQ>(a, b)
        }
        #[target_feature(enable = "avx512f")]
        pub(crate) fn eq(a: V, b: V) -> M {
            _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(a, b)
        }
        /// Not equal, or unordered (a NaN).
        #[target_feature(enable = "avx512f")]
        pub(crate) fn ne(a: V, b: V) -> M {
            _mm512_cmp_pd_mask::<_CMP_NEQ_UQ>(a, b)
        }

        eight_lane_code!("avx512f");
    }

    /// AVX2: two registers of four per quantity (lanes 0–3, 4–7), lane bits in a byte as with
    /// AVX-512, so the code above reads the same.
    pub(crate) mod avx2 {
        use super::super::*;
        use core::arch::x86_64::*;

        /// Lanes 0–3 and 4–7.
        #[derive(Clone, Copy)]
        pub(crate) struct V(__m256d, __m256d);
        pub(crate) type M = u8;

        /// Applies `$f` to both halves of the operands.
        macro_rules! halves {
            ($f:ident($($v:expr),*)) => {
                V($f($($v.0),*), $f($($v.1),*))
            };
        }

        /// Lane bits of the comparison `P` on both halves.
        #[target_feature(enable = "avx2")]
        fn cmp<const P: i32>(a: V, b: V) -> M {
            let (lo, hi) = (_mm256_cmp_pd::<P>(a.0, b.0), _mm256_cmp_pd::<P>(a.1, b.1));
            (_mm256_movemask_pd(lo) | (_mm256_movemask_pd(hi) << 4)) as M
        }
        /// The all-ones lanes of four lane bits.
        #[target_feature(enable = "avx2")]
        fn lanes_of(bits: M) -> __m256d {
            let sel = _mm256_setr_epi64x(1, 2, 4, 8);
            let b = _mm256_and_si256(_mm256_set1_epi64x(i64::from(bits)), sel);
            _mm256_castsi256_pd(_mm256_cmpeq_epi64(b, sel))
        }

        #[target_feature(enable = "avx2")]
        pub(crate) fn splat(a: f64) -> V {
            V(_mm256_set1_pd(a), _mm256_set1_pd(a))
        }
        #[target_feature(enable = "avx2")]
        pub(crate) fn load(a: &L) -> V {
            // SAFETY: `a` is eight f64 (unaligned loads are allowed).
            unsafe { V(_mm256_loadu_pd(a.as_ptr()), _mm256_loadu_pd(a.as_ptr().add(4))) }
        }
        #[target_feature(enable = "avx2")]
        pub(crate) fn store(v: V, a: &mut L) {
            // SAFETY: `a` is eight f64.
            unsafe {
                _mm256_storeu_pd(a.as_mut_ptr(), v.0);
                _mm256_storeu_pd(a.as_mut_ptr().add(4), v.1);
            }
        }
        #[target_feature(enable = "avx2")]
        pub(crate) fn add(a: V, b: V) -> V {
            halves!(_mm256_add_pd(a, b))
        }
        #[target_feature(enable = "avx2")]
        pub(crate) fn sub(a: V, b: V) -> V {
            halves!(_mm256_sub_pd(a, b))
        }
        #[target_feature(enable = "avx2")]
        pub(crate) fn mul(a: V, b: V) -> V {
            halves!(_mm256_mul_pd(a, b))
        }
        #[target_feature(enable = "avx2")]
        pub(crate) fn div(a: V, b: V) -> V {
            halves!(_mm256_div_pd(a, b))
        }
        #[target_feature(enable = "avx2")]
        pub(crate) fn sqrt(a: V) -> V {
            halves!(_mm256_sqrt_pd(a))
        }
        /// `maxpd`, as in the AVX-512 module.
        #[target_feature(enable = "avx2")]
        pub(crate) fn max(a: V, b: V) -> V {
            halves!(_mm256_max_pd(a, b))
        }
        /// The sign bit cleared.
        #[target_feature(enable = "avx2")]
        pub(crate) fn abs(a: V) -> V {
            let sign = _mm256_set1_pd(-0.0);
            V(_mm256_andnot_pd(sign, a.0), _mm256_andnot_pd(sign, a.1))
        }
        /// `a` where `m` is clear, `b` where it is set.
        #[target_feature(enable = "avx2")]
        pub(crate) fn pick(m: M, a: V, b: V) -> V {
            V(
                _mm256_blendv_pd(a.0, b.0, lanes_of(m & 15)),
                _mm256_blendv_pd(a.1, b.1, lanes_of(m >> 4)),
            )
        }
        #[target_feature(enable = "avx2")]
        pub(crate) fn lt(a: V, b: V) -> M {
            cmp::<_CMP_LT_OQ>(a, b)
        }
        #[target_feature(enable = "avx2")]
        pub(crate) fn le(a: V, b: V) -> M {
            cmp::<_CMP_LE_OQ>(a, b)
        }
        #[target_feature(enable = "avx2")]
        pub(crate) fn gt(a: V, b: V) -> M {
            cmp::<_CMP_GT_OQ>(a, b)
        }
        #[target_feature(enable = "avx2")]
        pub(crate) fn ge(a: V, b: V) -> M {
            cmp::<_CMP_GE_OQ>(a, b)
        }
        #[target_feature(enable = "avx2")]
        pub(crate) fn eq(a: V, b: V) -> M {
            cmp::<_CMP_EQ_OQ>(a, b)
        }
        /// Not equal, or unordered (a NaN).
        #[target_feature(enable = "avx2")]
        pub(crate) fn ne(a: V, b: V) -> M {
            cmp::<_CMP_NEQ_UQ>(a, b)
        }

        eight_lane_code!("avx2");
    }
}
