//! Every vector backend against the scalar one, operation by operation, bit for bit; and the gathers' clamps.
//! Backends the CPU lacks are skipped with a printed reason.

use super::*;

fn rng(seed: u64) -> impl FnMut() -> f64 {
    brickcast_testing::uniform_rng(seed)
}

/// Runs `check` with every available vector backend.
pub(crate) fn with_backends(check: impl Fn(&dyn Fn(Isa) -> bool)) {
    check(&|isa| {
        let ok = isa.available();
        if !ok {
            brickcast_testing::skipped(&format!("{} not available on this CPU", isa.name()));
        }
        ok
    });
}

/// Lane-wise results of backend `s` for `n` random inputs, compared with the scalar backend.
fn compare<S: Simd>(s: S) {
    let sc = Scalar;
    let mut r = rng(0x9e37_79b9_7f4a_7c15);
    let n = S::LANES;
    for round in 0..2000 {
        let fa: Vec<f32> = (0..16).map(|_| (r() * 4000.0 - 2000.0) as f32).collect();
        let mut fb: Vec<f32> = (0..16).map(|_| (r() * 4000.0 - 2000.0) as f32).collect();
        if round % 3 == 0 {
            fb[..4].copy_from_slice(&fa[..4]);
        }
        let ia: Vec<i32> = (0..16).map(|_| (r() * 1e9) as i32 - 500_000_000).collect();
        let ib: Vec<i32> = (0..16).map(|_| (r() * 1e9) as i32 - 500_000_000).collect();
        let bits = (r() * 65536.0) as u32 & ((1 << n) - 1) as u32;
        let (a, b) = (s.f_load(&fa), s.f_load(&fb));
        let (x, y) = (s.i_load(&ia), s.i_load(&ib));
        let m = s.m_from_bits(bits);
        let fl = |v: S::F| s.f_lanes(v);
        let il = |v: S::I| s.i_lanes(v);
        for l in 0..n {
            let (p, q) = (fa[l], fb[l]);
            let (u, v) = (super::scalar::W(ia[l]), super::scalar::W(ib[l]));
            let eqf = |got: f32, want: f32, what: &str| {
                assert_eq!(got.to_bits(), want.to_bits(), "{what} lane {l}: {p} {q}")
            };
            eqf(fl(a + b)[l], p + q, "add");
            eqf(fl(a - b)[l], p - q, "sub");
            eqf(fl(a * b)[l], p * q, "mul");
            eqf(fl(a / b)[l], p / q, "div");
            eqf(fl(s.f_min(a, b))[l], sc.f_min(p, q), "min");
            eqf(fl(s.f_max(a, b))[l], sc.f_max(p, q), "max");
            eqf(
                fl(s.f_sqrt(s.f_abs(a)))[l],
                sc.f_sqrt(sc.f_abs(p)),
                "sqrt abs",
            );
            eqf(fl(s.i_to_f(x))[l], sc.i_to_f(u), "i_to_f");
            assert_eq!(il(s.f_to_i(a))[l], sc.f_to_i(p).0, "f_to_i");
            assert_eq!(s.m_bits(s.f_lt(a, b)) >> l & 1 == 1, p < q, "lt");
            assert_eq!(s.m_bits(s.f_gt(a, b)) >> l & 1 == 1, p > q, "gt");
            let mb = bits >> l & 1 == 1;
            eqf(fl(s.f_select(m, a, b))[l], sc.f_select(mb, p, q), "select");
            assert_eq!(il(x + y)[l], (u + v).0, "iadd");
            assert_eq!(il(x - y)[l], (u - v).0, "isub");
            assert_eq!(il(x & y)[l], (u & v).0);
            assert_eq!(il(x | y)[l], (u | v).0);
            assert_eq!(il(x ^ y)[l], (u ^ v).0);
            assert_eq!(il(s.i_shl::<7>(x))[l], sc.i_shl::<7>(u).0, "shl");
            assert_eq!(il(s.i_shr::<9>(x))[l], sc.i_shr::<9>(u).0, "shr");
            let sh = s.i_splat(13);
            assert_eq!(
                il(s.i_shrv(x, sh))[l],
                sc.i_shrv(u, super::scalar::W(13)).0,
                "shrv"
            );
            assert_eq!(s.m_bits(s.i_eq(x, x)) >> l & 1, 1);
            assert_eq!(
                s.m_bits(s.i_lt_u(x, y)) >> l & 1 == 1,
                sc.i_lt_u(u, v),
                "lt_u"
            );
            assert_eq!(s.m_bits(s.i_lt(x, y)) >> l & 1 == 1, ia[l] < ib[l], "lt");
            assert_eq!(il(s.i_select(m, x, y))[l], sc.i_select(mb, u, v).0);
            assert_eq!(
                il(s.i_add_if(m, x, y))[l],
                sc.i_add_if(mb, u, v).0,
                "add_if"
            );
        }
        assert_eq!(s.m_bits(m), bits);
        let mut out = [7.0f32; 17];
        s.f_store(a, &mut out);
        assert!(out[..n]
            .iter()
            .zip(&fa)
            .all(|(o, v)| o.to_bits() == v.to_bits()));
        assert!(out[n..].iter().all(|&o| o == 7.0), "f_store wrote past n");
        assert_eq!(s.m_bits(s.m_first(n / 2)), (1 << (n / 2)) - 1);
        // Compress keeps the set lanes' values in order.
        let ci = il(s.i_compress(m, x));
        // And by a plan, the same.
        let plan = s.compress_plan(m);
        let cp = fl(s.f_compress_by(plan, a));
        let cip = il(s.i_compress_by(plan, x));
        let mut j = 0;
        for l in 0..n {
            if bits >> l & 1 == 1 {
                assert_eq!(ci[j], ia[l], "compress");
                assert_eq!(cp[j].to_bits(), fa[l].to_bits(), "compress by plan");
                assert_eq!(cip[j], ia[l], "compress by plan");
                j += 1;
            }
        }
        // Table lookups and gathers, including indices that must be clamped.
        let t16: [i32; 16] = std::array::from_fn(|i| ia[i] ^ 0x55);
        let tf: Vec<f32> = (0..37).map(|i| i as f32 * 1.5 - 3.0).collect();
        let tu: Vec<u32> = (0..37).map(|i| i * 7 + 1).collect();
        let tu16: Vec<u16> = (0..41).map(|i| (i * 1000 + 7) as u16).collect();
        let idx: Vec<i32> = (0..16).map(|_| (r() * 50.0) as i32 - 5).collect();
        let iv = s.i_load(&idx);
        let g = fl(s.gather_f32(&tf, iv, m));
        let gu = il(s.gather_u32(&tu, iv, m));
        let (g0, g1) = s.gather_f32x2(&tf, iv);
        let (g0, g1) = (fl(g0), fl(g1));
        let g6 = s.gather_f32x6(&tf, iv).map(fl);
        let o = 9;
        let gp = il(s.gather_u16x2(&tu16, o, iv, m));
        let (q0, q1) = s.gather_u16x4(&tu16, o, iv, m);
        let (q0, q1) = (il(q0), il(q1));
        let tb = il(s.table16(&t16, iv));
        let t8: [i32; 8] = std::array::from_fn(|i| ia[i] ^ 0x3c);
        let tb8 = il(s.table8(&t8, iv));
        let t32: [u32; 32] = std::array::from_fn(|i| (i as u32).wrapping_mul(0x9e37_79b9));
        let tb32 = il(s.table32(&t32, iv));
        let lu = il(s.load_u16(&tu16, 3));
        for l in 0..n {
            let w = super::scalar::W(idx[l]);
            let mb = bits >> l & 1 == 1;
            assert_eq!(
                g[l].to_bits(),
                sc.gather_f32(&tf, w, mb).to_bits(),
                "gather_f32 {}",
                idx[l]
            );
            assert_eq!(gu[l], sc.gather_u32(&tu, w, mb).0, "gather_u32");
            let (h0, h1) = sc.gather_f32x2(&tf, w);
            assert_eq!((g0[l], g1[l]), (h0, h1), "gather_f32x2 {}", idx[l]);
            let h6 = sc.gather_f32x6(&tf, w);
            for (j, h) in h6.iter().enumerate() {
                assert_eq!(
                    g6[j][l].to_bits(),
                    h.to_bits(),
                    "gather_f32x6 {} +{j}",
                    idx[l]
                );
            }
            assert_eq!(
                gp[l],
                sc.gather_u16x2(&tu16, o, w, mb).0,
                "gather_u16x2 {}",
                idx[l]
            );
            let (r0, r1) = sc.gather_u16x4(&tu16, o, w, mb);
            assert_eq!((q0[l], q1[l]), (r0.0, r1.0), "gather_u16x4 {}", idx[l]);
            assert_eq!(tb[l], sc.table16(&t16, w).0, "table16");
            assert_eq!(tb8[l], sc.table8(&t8, w).0, "table8 {}", idx[l]);
            assert_eq!(tb8[l], t8[(idx[l] & 7) as usize], "table8 {}", idx[l]);
            assert_eq!(tb32[l], sc.table32(&t32, w).0, "table32 {}", idx[l]);
            assert_eq!(lu[l], tu16[3 + l] as i32, "load_u16");
        }
    }
}

/// Runs the generic check `$check` with every vector backend the CPU has (the others reported as skipped).
macro_rules! on_vector_backends {
    ($check:ident) => {
        with_backends(|ok| {
            #[cfg(target_arch = "x86_64")]
            {
                if ok(Isa::Avx2) {
                    $check(Avx2::detect().unwrap());
                }
                if ok(Isa::Avx512) {
                    $check(Avx512::detect().unwrap());
                }
            }
            #[cfg(not(target_arch = "x86_64"))]
            let _ = ok;
        })
    };
}

#[test]
fn vector_backends_equal_the_scalar_one() {
    on_vector_backends!(compare);
}

/// [`Simd::load_u16_rows`] of backend `s`: every run equals the scalar loads lane by lane, and a row whose
/// `LANES + 2` values would pass the slice's end (or overflow) refuses the whole stencil.
fn rows_equal_scalar_loads<S: Simd>(s: S) {
    let n = S::LANES;
    let t: Vec<u16> = (0..200u32)
        .map(|i| (i.wrapping_mul(2654) % 65521) as u16)
        .collect();
    let mut r = rng(0x51ed_270b);
    for _ in 0..200 {
        let rows: [usize; 9] = std::array::from_fn(|_| (r() * (t.len() - n - 2) as f64) as usize);
        let v = s.load_u16_rows(&t, &rows).expect("every row fits");
        for (i, run) in v.iter().enumerate() {
            let lanes = s.i_lanes(*run);
            for (l, &got) in lanes.iter().take(n).enumerate() {
                let want = Scalar.load_u16(&t, rows[i / 3] + i % 3 + l).0;
                assert_eq!(
                    got,
                    want,
                    "{}: row {} dx {} lane {l}",
                    std::any::type_name::<S>(),
                    i / 3,
                    i % 3
                );
            }
        }
        // The last row's end one past the slice: refused.
        let mut over = rows;
        over[8] = t.len() - n - 1;
        assert!(
            s.load_u16_rows(&t, &over).is_none(),
            "{}",
            std::any::type_name::<S>()
        );
        over[8] = usize::MAX - 1;
        assert!(
            s.load_u16_rows(&t, &over).is_none(),
            "{}",
            std::any::type_name::<S>()
        );
    }
    // Exactly at the end: accepted.
    let rows = [t.len() - n - 2; 9];
    assert!(
        s.load_u16_rows(&t, &rows).is_some(),
        "{}",
        std::any::type_name::<S>()
    );
}

#[test]
fn load_u16_rows_equals_the_scalar_loads() {
    rows_equal_scalar_loads(Scalar);
    on_vector_backends!(rows_equal_scalar_loads);
}

#[test]
fn scalar_gathers_clamp_into_the_slice() {
    let s = Scalar;
    let t = [1.0f32, 2.0, 3.0];
    assert_eq!(s.gather_f32(&t, scalar::W(-1), true), 3.0);
    assert_eq!(s.gather_f32(&t, scalar::W(99), true), 3.0);
    assert_eq!(s.gather_f32(&t, scalar::W(99), false), 0.0);
    assert_eq!(s.gather_f32x2(&t, scalar::W(7)), (2.0, 3.0));
    let t8: Vec<f32> = (0..9).map(|i| i as f32).collect();
    assert_eq!(
        s.gather_f32x6(&t8, scalar::W(-3)),
        [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    );
    assert_eq!(
        s.gather_f32x6(&t8, scalar::W(0)),
        [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    );
    let u = [1u16, 2, 3, 4];
    assert_eq!(s.gather_u16x2(&u, 2, scalar::W(-9), true).0, 1 | 2 << 16);
    assert_eq!(s.gather_u16x2(&u, 2, scalar::W(9), true).0, 3 | 4 << 16);
    let q = |i: i32| {
        let (a, b) = s.gather_u16x4(&u, 1, scalar::W(i), true);
        (a.0, b.0)
    };
    assert_eq!(q(-9), (1 | 2 << 16, 3 | 4 << 16));
    assert_eq!(q(9), (1 | 2 << 16, 3 | 4 << 16));
    assert_eq!(s.gather_u16x4(&u, 0, scalar::W(0), false).0 .0, 0);
}

#[test]
fn isa_names_parse_and_auto_resolves() {
    for isa in [Isa::Auto, Isa::Scalar, Isa::Avx2, Isa::Avx512] {
        assert_eq!(isa.name().parse::<Isa>().unwrap(), isa);
    }
    assert!("sse9".parse::<Isa>().is_err());
    assert!(Isa::Auto.resolve().available());
    assert_ne!(Isa::Auto.resolve(), Isa::Auto);
}

/// A job of lanes: per lane, `x / (table[idx] + 1)` (a gather and a division, so that the backend's own
/// instructions run).
struct Quotients<'a> {
    table: &'a [u32],
    idx: &'a [i32; 16],
    x: &'a [f32; 16],
}

impl WithSimd for Quotients<'_> {
    type Output = [f32; 16];
    #[inline(always)]
    fn with<S: Simd>(self, s: S) -> [f32; 16] {
        let mut out = [0f32; 16];
        let mut i = 0;
        while i < 16 {
            let g = s.gather_u32(self.table, s.i_load(&self.idx[i..]), s.m_first(S::LANES));
            let q = s.f_load(&self.x[i..]) / (s.i_to_f(g) + s.f_splat(1.0));
            s.f_store(q, &mut out[i..]);
            i += S::LANES;
        }
        out
    }
}

/// [`Simd::outline`] of backend `s` (its never-inlined entry, reached by an `unsafe` call on the vector
/// backends) gives the lanes that the job run in place and on the scalar backend give.
fn outline_equals_inline<S: Simd>(s: S) {
    let table: Vec<u32> = (0..64u32).map(|i| i * 7 + 3).collect();
    let mut r = rng(0x2545_f491_4f6c);
    for _ in 0..200 {
        let idx: [i32; 16] = std::array::from_fn(|_| (r() * 64.0) as i32);
        let x: [f32; 16] = std::array::from_fn(|_| (r() * 100.0 - 50.0) as f32);
        let job = || Quotients {
            table: &table,
            idx: &idx,
            x: &x,
        };
        let want = job().with(Scalar).map(f32::to_bits);
        let name = std::any::type_name::<S>();
        assert_eq!(s.outline(job()).map(f32::to_bits), want, "{name} outlined");
        assert_eq!(job().with(s).map(f32::to_bits), want, "{name} in place");
    }
}

#[test]
fn outline_equals_inline_on_every_backend() {
    outline_equals_inline(Scalar);
    on_vector_backends!(outline_equals_inline);
}
