//! The bond step ([`crate::bond::advance`]) over eight bonds at once (AVX-512, or AVX2 as two
//! halves of four, with [`crate::lanes`]' helpers). Each lane makes
//! exactly the scalar step's operations in its order (no fused multiply–add), so a lane gives the
//! scalar step's bits. A lane takes the scalar path instead when the scalar step would leave the
//! common case: no bond parameters, coincident centres or a non-finite separation, a frame turning
//! by 1e-3 rad or more in one step (the scalar step then uses `atan2` and `sin_cos`), or non-finite
//! stresses (so a NaN from any input is the scalar step's NaN too). In a bonded bed that is almost
//! never, and the bits are the same either way.

use crate::bond::{advance, Bond, BondInputs, BreakMode};
use crate::lanes::LANES;
#[cfg(target_arch = "x86_64")]
use crate::{
    lanes::{L, L3},
    vec3::Vec3,
};

/// A test's choice of the scalar step or one instruction set's lanes, so tests can compare them.
#[cfg(test)]
pub(crate) static CHOICE: crate::lanes::TestChoice = crate::lanes::TestChoice::new();
/// Bonds of full batches advanced by the eight-lane step and by the scalar one (tests check both ran).
#[cfg(test)]
static WIDE: crate::lanes::PerIsa = crate::lanes::PerIsa::new();
#[cfg(test)]
static NARROW: crate::lanes::PerIsa = crate::lanes::PerIsa::new();

#[cfg(target_arch = "x86_64")]
/// What the step reads per lane.
#[derive(Default)]
struct Batch {
    /// Separation of j from i (m), shortest image.
    d: L3,
    ri: L,
    rj: L,
    vi: L3,
    vj: L3,
    wi: L3,
    wj: L3,
    /// The bond's state before the step.
    normal: L3,
    ft: L3,
    mb: L3,
    fn_: L,
    mn: L,
    /// Disk radius, area and polar moment (the scalar expressions, evaluated at the gather).
    radius: L,
    area: L,
    polar: L,
    /// Normal and shear stiffness per unit area, critical normal and shear stress.
    kn: L,
    ks: L,
    sc: L,
    tc: L,
}

#[cfg(target_arch = "x86_64")]
/// What the step gives per lane.
#[derive(Default)]
struct Out {
    /// Bit l set when lane l stayed in the common case (the other fields are meaningless elsewhere).
    ok: u8,
    /// Bit l set when lane l broke on normal stress, or (and not on normal) on shear stress.
    broke_normal: u8,
    broke_shear: u8,
    normal: L3,
    ft: L3,
    mb: L3,
    fn_: L,
    mn: L,
    /// r_i + r_j − |d|.
    overlap: L,
}

/// The eight-lane step that runs here, if any.
fn covered() -> Option<crate::lanes::Isa> {
    #[cfg(test)]
    return CHOICE.get();
    #[cfg(not(test))]
    crate::lanes::available()
}

/// Advances every bond of `bonds` (its particles in the slots at the same place of `ends`) by `dt`,
/// eight at a time where the CPU allows, with the scalar step's bits; pushes to `broke` the index
/// and mode of each that broke, in increasing index.
pub(crate) fn advance_all(
    bonds: &mut [Bond],
    ends: &[[u32; 2]],
    c: &BondInputs<'_>,
    dt: f64,
    broke: &mut Vec<(usize, BreakMode)>,
) {
    let isa = covered();
    let split = if isa.is_some() {
        bonds.len() - bonds.len() % LANES
    } else {
        0
    };
    #[cfg(target_arch = "x86_64")]
    if let Some(isa) = isa.filter(|_| split > 0) {
        let (mut batch, mut out) = (Batch::default(), Out::default());
        let chunks = bonds[..split]
            .chunks_exact_mut(LANES)
            .zip(ends[..split].chunks_exact(LANES));
        for (batch_no, (bs, es)) in chunks.enumerate() {
            let mut have = 0u8;
            for (l, (bond, &e)) in bs.iter().zip(es).enumerate() {
                if gather(bond, e, c, l, &mut batch).is_some() {
                    have |= 1 << l;
                }
            }
            // SAFETY: `covered` found `isa` on this CPU.
            unsafe {
                match isa {
                    crate::lanes::Isa::Avx512 => x86::avx512::step(&batch, dt, &mut out),
                    crate::lanes::Isa::Avx2 => x86::avx2::step(&batch, dt, &mut out),
                }
            };
            let wide = have & out.ok;
            for (l, (bond, &e)) in bs.iter_mut().zip(es).enumerate() {
                let mode = if wide & (1 << l) != 0 {
                    scatter(bond, &out, l)
                } else {
                    advance(bond, e, c, dt)
                };
                if let Some(mode) = mode {
                    broke.push((batch_no * LANES + l, mode));
                }
            }
            #[cfg(test)]
            {
                WIDE.add(isa, wide.count_ones() as usize);
                NARROW.add(isa, wide.count_zeros() as usize);
            }
        }
    }
    for (k, (bond, &e)) in bonds.iter_mut().zip(ends).enumerate().skip(split) {
        if let Some(mode) = advance(bond, e, c, dt) {
            broke.push((k, mode));
        }
    }
}

#[cfg(target_arch = "x86_64")]
fn put3(a: &mut L3, l: usize, v: Vec3) {
    (a[0][l], a[1][l], a[2][l]) = (v.x, v.y, v.z);
}

#[cfg(target_arch = "x86_64")]
fn get3(a: &L3, l: usize) -> Vec3 {
    Vec3::new(a[0][l], a[1][l], a[2][l])
}

#[cfg(target_arch = "x86_64")]
/// Fills lane `l` with `bond` and its particles; `None` (lane left to the scalar step) without
/// bond parameters.
fn gather(bond: &Bond, [i, j]: [u32; 2], c: &BondInputs<'_>, l: usize, b: &mut Batch) -> Option<()> {
    let p = c.p;
    let (i, j) = (i as usize, j as usize);
    let params = c.materials.bond(p.material[i], p.material[j])?;
    put3(&mut b.d, l, c.per.min_image(p.position[j] - p.position[i]));
    (b.ri[l], b.rj[l]) = (p.radius[i], p.radius[j]);
    put3(&mut b.vi, l, p.velocity[i]);
    put3(&mut b.vj, l, p.velocity[j]);
    put3(&mut b.wi, l, p.angular_velocity[i]);
    put3(&mut b.wj, l, p.angular_velocity[j]);
    put3(&mut b.normal, l, bond.normal);
    put3(&mut b.ft, l, bond.ft);
    put3(&mut b.mb, l, bond.mb);
    (b.fn_[l], b.mn[l]) = (bond.fn_, bond.mn);
    (b.radius[l], b.area[l], b.polar[l]) = (bond.radius, bond.area(), bond.polar_moment());
    (b.kn[l], b.ks[l]) = (params.normal_stiffness, params.shear_stiffness);
    (b.sc[l], b.tc[l]) = (params.critical_normal_stress, params.critical_shear_stress);
    Some(())
}

#[cfg(target_arch = "x86_64")]
/// Writes lane `l`'s new state to `bond` and returns how it broke, if it did.
fn scatter(bond: &mut Bond, o: &Out, l: usize) -> Option<BreakMode> {
    bond.normal = get3(&o.normal, l);
    bond.ft = get3(&o.ft, l);
    bond.mb = get3(&o.mb, l);
    (bond.fn_, bond.mn, bond.overlap) = (o.fn_[l], o.mn[l], o.overlap[l]);
    if o.broke_normal & (1 << l) != 0 {
        Some(BreakMode::Normal)
    } else if o.broke_shear & (1 << l) != 0 {
        Some(BreakMode::Shear)
    } else {
        None
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    //! The step once per instruction set, on [`crate::lanes::x86`]'s primitives.

    /// The bond step on a module's lane helpers, each function compiled with `$feat`.
    macro_rules! bond_step {
        ($feat:literal) => {
            /// x > 0 and finite (NaN is not).
            #[target_feature(enable = $feat)]
            fn positive_finite(x: V) -> M {
                gt(x, splat(0.0)) & lt(x, splat(f64::INFINITY))
            }

            /// |x| < ∞ (NaN is not).
            #[target_feature(enable = $feat)]
            fn finite(x: V) -> M {
                lt(abs(x), splat(f64::INFINITY))
            }

            /// `Rotation::about`'s series for angles below 1e-3: (sin, 1 − cos).
            #[target_feature(enable = $feat)]
            fn series(angle: V) -> (V, V) {
                let one = splat(1.0);
                let a2 = mul(angle, angle);
                let sin = mul(
                    angle,
                    sub(
                        one,
                        mul(mul(a2, splat(1.0 / 6.0)), sub(one, mul(a2, splat(1.0 / 20.0)))),
                    ),
                );
                let omc = mul(
                    mul(splat(0.5), a2),
                    sub(
                        one,
                        mul(mul(a2, splat(1.0 / 12.0)), sub(one, mul(a2, splat(1.0 / 30.0)))),
                    ),
                );
                (sin, omc)
            }

            /// A rotation per lane as `Rotation` holds it; `id` marks the identity lanes.
            #[derive(Clone, Copy)]
            struct Turn {
                axis: V3,
                sin: V,
                omc: V,
                id: M,
            }

            /// `Rotation::apply`.
            #[target_feature(enable = $feat)]
            fn apply(r: Turn, v: V3) -> V3 {
                let k = r.axis;
                let turned = add3(
                    add3(scale(v, sub(splat(1.0), r.omc)), scale(cross(k, v), r.sin)),
                    scale(k, mul(dot(k, v), r.omc)),
                );
                pick3(r.id, turned, v)
            }

            /// `Bond::update`'s carry: turned by `r`, then by the spin, then put back in the plane ⟂ `n`.
            #[target_feature(enable = $feat)]
            fn carry(v: V3, r: Turn, spin: Turn, n: V3) -> V3 {
                let v = apply(spin, apply(r, v));
                sub3(v, scale(n, dot(v, n)))
            }

            /// `bond::advance` from the gather on, for the eight lanes of `b`.
            #[target_feature(enable = $feat)]
            pub(in crate::bond_lanes) fn step(b: &Batch, dt: f64, out: &mut Out) {
                let (zero, one, minus, small) = (splat(0.0), splat(1.0), splat(-1.0), splat(1e-3));
                let d = load3(&b.d);
                let dist = sqrt(dot(d, d));
                let mut ok = positive_finite(dist);
                let n = scale(d, div(one, dist));
                let (ri, rj) = (load(&b.ri), load(&b.rj));
                let overlap = sub(add(ri, rj), dist);
                let half_overlap = mul(splat(0.5), overlap);
                let (arm_i, arm_j) = (sub(ri, half_overlap), sub(rj, half_overlap));
                let old = load3(&b.normal);
                let sum = add3(old, n);
                let sum_len = sqrt(dot(sum, sum));
                ok &= positive_finite(sum_len);
                let h = scale(sum, div(one, sum_len));
                let (wi, wj) = (load3(&b.wi), load3(&b.wj));
                let vrel = sub3(
                    add3(load3(&b.vi), cross(wi, scale(h, arm_i))),
                    add3(load3(&b.vj), cross(wj, scale(h, mul(arm_j, minus)))),
                );
                let wrel = sub3(wi, wj);
                let wmean = scale(add3(wi, wj), splat(0.5));

                // rotation_between(old, n) by its series; no turn at all when the normals are the same.
                let axis = cross(old, n);
                let s = sqrt(dot(axis, axis));
                let c = dot(old, n);
                let still = eq(s, zero);
                ok &= still | (gt(s, zero) & lt(s, small) & gt(c, zero));
                let inv_c = div(one, c);
                let t = mul(s, inv_c);
                let t2 = mul(t, t);
                let ratio = mul(
                    sub(one, mul(t2, sub(splat(1.0 / 3.0), mul(t2, splat(1.0 / 5.0))))),
                    inv_c,
                );
                let rot = scale(axis, ratio);
                // Rotation::with_half(rot).
                let angle = sqrt(dot(rot, rot));
                let rot_id = still | eq(angle, zero);
                ok &= rot_id | lt(angle, small);
                let rot_axis = scale(rot, div(one, angle));
                let (sin, omc) = series(angle);
                let full = Turn {
                    axis: rot_axis,
                    sin,
                    omc,
                    id: rot_id,
                };
                let (sin, omc) = series(mul(splat(0.5), angle));
                let half = Turn {
                    axis: rot_axis,
                    sin,
                    omc,
                    id: rot_id,
                };
                // The spin about n: Rotation::new(n · (ω̄·n) dt).
                let theta = scale(n, mul(dot(wmean, n), splat(dt)));
                let spin_angle = sqrt(dot(theta, theta));
                let spin_id = eq(spin_angle, zero);
                ok &= spin_id | lt(spin_angle, small);
                let (sin, omc) = series(spin_angle);
                let spin = Turn {
                    axis: scale(theta, div(one, spin_angle)),
                    sin,
                    omc,
                    id: spin_id,
                };

                let ft = carry(load3(&b.ft), full, spin, n);
                let mb = carry(load3(&b.mb), full, spin, n);
                let (area, polar) = (load(&b.area), load(&b.polar));
                let inertia = mul(splat(0.5), polar);
                let un = dot(vrel, h);
                let vt = sub3(vrel, scale(h, un));
                let wn = dot(wrel, h);
                let wt = sub3(wrel, scale(h, wn));
                let (kn, ks, dtv) = (load(&b.kn), load(&b.ks), splat(dt));
                let (neg_kn, neg_ks) = (mul(kn, minus), mul(ks, minus));
                let fn_ = add(load(&b.fn_), mul(mul(mul(kn, area), un), dtv));
                let ft = add3(ft, carry(scale(vt, mul(mul(neg_ks, area), dtv)), half, spin, n));
                let mn = add(load(&b.mn), mul(mul(mul(neg_ks, polar), wn), dtv));
                let mb = add3(
                    mb,
                    carry(scale(wt, mul(mul(neg_kn, inertia), dtv)), half, spin, n),
                );

                // Bond::stresses.
                let inv_r = div(one, load(&b.radius));
                let inv_a = mul(mul(inv_r, inv_r), splat(1.0 / PI));
                let arm = mul(inv_a, inv_r);
                let sigma = add(
                    mul(mul(fn_, minus), inv_a),
                    mul(sqrt(dot(mb, mb)), mul(splat(4.0), arm)),
                );
                let tau = add(mul(sqrt(dot(ft, ft)), inv_a), mul(abs(mn), mul(splat(2.0), arm)));
                let broke_normal = gt(sigma, load(&b.sc));
                ok &= finite(sigma) & finite(tau);

                out.ok = ok;
                out.broke_normal = broke_normal;
                out.broke_shear = !broke_normal & gt(tau, load(&b.tc));
                store3(n, &mut out.normal);
                store3(ft, &mut out.ft);
                store3(mb, &mut out.mb);
                store(fn_, &mut out.fn_);
                store(mn, &mut out.mn);
                store(overlap, &mut out.overlap);
            }
        };
    }

    pub(super) mod avx512 {
        use super::super::*;
        use crate::lanes::x86::avx512::*;
        use core::f64::consts::PI;

        bond_step!("avx512f");
    }

    pub(super) mod avx2 {
        use super::super::*;
        use crate::lanes::x86::avx2::*;
        use core::f64::consts::PI;

        bond_step!("avx2");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bond::{BondContactRadius, BondParams};
    use crate::lattice_bed::LatticeBed;
    use crate::vec3::Vec3;

    /// A bonded block shaken hard (some bonds break, some spin fast enough for the scalar path)
    /// on `threads`, or (`calm`) left at rest without gravity, so that no bond frame turns or
    /// spins at all (the lanes' identity rotations): the bits of every particle and bond after
    /// 300 steps.
    fn shaken(threads: usize, calm: bool) -> Vec<u64> {
        let mut bed = LatticeBed::anchor([6, 6, 10]);
        bed.spacing = 0.0041;
        bed.jitter = 0.00004;
        bed.threads = threads;
        let mut sim = bed
            .build_with(|materials, opts| {
                let b = BondParams::new(1e9, 1e9, 3e4, 3e4).with_contact_radius(BondContactRadius::Scale(1.1));
                if calm {
                    opts.gravity = Vec3::ZERO;
                }
                materials.set_bond(0, 0, b)
            })
            .unwrap();
        let mut rng = crate::generate::Rng::new(11);
        let mut u = |s: f64| if calm { 0.0 } else { s * (2.0 * rng.uniform() - 1.0) };
        let pm = sim.particles_mut();
        for v in pm.velocities_mut() {
            *v = Vec3::new(u(0.3), u(0.3), u(0.3));
        }
        // Every tenth particle spins at up to 3000 rad/s: its bonds turn by more than 1e-3 rad a step.
        for (k, w) in pm.angular_velocities_mut().iter_mut().enumerate() {
            let s = if k % 10 == 0 { 3000.0 } else { 30.0 };
            *w = Vec3::new(u(s), u(s), u(s));
        }
        sim.run(300).unwrap();
        assert!(
            sim.bonds_intact() > 0 && (calm || sim.bonds_broken() > 0),
            "{} intact, {} broken",
            sim.bonds_intact(),
            sim.bonds_broken()
        );
        let p = sim.particles();
        let vecs = [p.positions(), p.velocities(), p.angular_velocities()];
        let mut bits: Vec<u64> = vecs
            .iter()
            .flat_map(|v| v.iter().flat_map(|v| [v.x, v.y, v.z]))
            .map(f64::to_bits)
            .collect();
        for b in sim.bonds() {
            let (n, t, m) = (b.normal(), b.shear_force(), b.bending_moment());
            let vals = [
                n.x,
                n.y,
                n.z,
                t.x,
                t.y,
                t.z,
                m.x,
                m.y,
                m.z,
                b.normal_force(),
                b.twisting_moment(),
            ];
            bits.extend(vals.map(f64::to_bits));
        }
        bits
    }

    #[test]
    fn the_eight_lane_bond_step_gives_the_scalar_steps_bits() {
        let mut check = crate::lanes::AgainstScalar::new(&CHOICE, [&WIDE, &NARROW]);
        for (threads, calm) in [(1, false), (2, false), (1, true)] {
            check.check(&format!("{threads} threads, calm {calm}"), || shaken(threads, calm));
        }
        check.assert_each_ran("bonds in full batches by eight lanes and by the scalar step");
    }
}
