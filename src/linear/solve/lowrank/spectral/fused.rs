//! The expansion's per-root work in four passes over the poles instead of about 25.
//!
//! Each root's eigenvectors take a start from the secular formula, one
//! Sherman–Morrison–Woodbury inverse step on each side, a normalization, and four
//! inner products. Written as separate vector loops (one per cdot, norm, scaling and
//! solve) that is about 25 passes over k poles per root, each reading its operands
//! from memory again. Here the same arithmetic runs in four passes, every quantity a
//! lane-wise array operation over blocks of [`L`] poles (so each line stays one vector
//! instruction), and with the same lanes and the same order of additions in every
//! partial sum as the separate loops had: the bits do not change.
//!
//! The pole arrays are padded to whole blocks ([`Padded`]) with a pole at 10¹⁵⁰ whose
//! weights are 0, so its entries come out exactly 0 in every pass and add nothing to
//! any sum (x + 0 = x): a partial sum over the padded blocks is the sum the unpadded
//! loops formed, tail lanes included.
use faer::c64;

use super::{det2, s_times, Basis, L};

/// Where the padding's pole sits: far enough that its entries vanish, near enough
/// that |λ − z|² stays finite.
const PAD_POLE: f64 = 1e150;

/// The pole arrays of [`Basis`] the expansion reads, padded to `kp` = a multiple of
/// [`L`] (the default is empty: a placeholder until the basis it pads is built).
#[derive(Default)]
pub(super) struct Padded {
    pub(super) kp: usize,
    lam_re: Vec<f64>,
    lam_im: Vec<f64>,
    u_re: [Vec<f64>; 2],
    u_im: [Vec<f64>; 2],
    w_re: [Vec<f64>; 2],
    w_im: [Vec<f64>; 2],
    c: [Vec<f64>; 8],
    generic: Vec<f64>,
    y0_re: Vec<f64>,
    y0_im: Vec<f64>,
    yb_re: Vec<f64>,
    yb_im: Vec<f64>,
}

impl Padded {
    pub(super) fn new(b: &Basis) -> Padded {
        let k = b.lam_re.len();
        let kp = k.div_ceil(L) * L;
        let pad = |x: &[f64], fill: f64| -> Vec<f64> {
            let mut v = x.to_vec();
            v.resize(kp, fill);
            v
        };
        let pad2 =
            |x: &[Vec<f64>; 2]| -> [Vec<f64>; 2] { std::array::from_fn(|a| pad(&x[a], 0.0)) };
        Padded {
            kp,
            lam_re: pad(&b.lam_re, PAD_POLE),
            lam_im: pad(&b.lam_im, 0.0),
            u_re: pad2(&b.u_re),
            u_im: pad2(&b.u_im),
            w_re: pad2(&b.w_re),
            w_im: pad2(&b.w_im),
            c: std::array::from_fn(|e| pad(&b.c[e], 0.0)),
            generic: pad(&b.generic, 0.0),
            y0_re: pad(&b.y0_re, 0.0),
            y0_im: pad(&b.y0_im, 0.0),
            yb_re: pad(&b.yb_re, 0.0),
            yb_im: pad(&b.yb_im, 0.0),
        }
    }
}

/// A complex vector as parts, padded like [`Padded`].
pub(super) struct Parts {
    pub(super) re: Vec<f64>,
    pub(super) im: Vec<f64>,
}

impl Parts {
    pub(super) fn zeros(kp: usize) -> Parts {
        Parts {
            re: vec![0.0; kp],
            im: vec![0.0; kp],
        }
    }
}

/// The per-root vectors, reused from root to root.
pub(super) struct Work {
    dinv: Parts,
    /// The right and left vectors: the starts, then the inverse steps' results.
    pub(super) r: Parts,
    pub(super) l: Parts,
    /// D⁻¹x of each side's inverse step.
    wr: Parts,
    wl: Parts,
}

impl Work {
    pub(super) fn new(kp: usize) -> Work {
        Work {
            dinv: Parts::zeros(kp),
            r: Parts::zeros(kp),
            l: Parts::zeros(kp),
            wr: Parts::zeros(kp),
            wl: Parts::zeros(kp),
        }
    }
}

#[inline(always)]
fn blk(x: &[f64], c: usize) -> &[f64; L] {
    x[c..c + L].try_into().expect("L lanes")
}

#[inline(always)]
fn blk_mut(x: &mut [f64], c: usize) -> &mut [f64; L] {
    (&mut x[c..c + L]).try_into().expect("L lanes")
}

/// The fixed reduction of L partial sums (that of `cdot` and `CVec::norm`).
#[inline(always)]
fn red(a: &[f64; L]) -> f64 {
    ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]))
}

/// One root's right eigenvector r (unit norm) and, unless `clustered`, its left one l
/// (unit norm) with the inner products [lᵀr, lᵀy₀, lᵀyb, lᵀud] — the start vectors of
/// the secular formula, one inverse step each side and the normalization, as the
/// separate loops computed them. None when a step's result is not finite (the whole
/// expansion is then refused, as before).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(super) fn root_vectors(
    p: &Padded,
    s: &[f64; 4],
    z: c64,
    t: c64,
    sk: usize,
    floor: f64,
    (q, h): ([c64; 2], [c64; 2]),
    (rv, lv): (c64, c64),
    ud: &Parts,
    clustered: bool,
    w: &mut Work,
) -> Option<Option<[c64; 4]>> {
    let m = start_pass(p, z, t, sk, floor, (q, h), (rv, lv), w);
    let (rn, ln) = (m.1.max(1e-300), m.2.max(1e-300));
    let m = m.0;
    let st = [s[0], s[2], s[1], s[3]]; // S̃ᵀ
    let mt = [m[0], m[2], m[1], m[3]];
    if clustered {
        let w2 = step_out::<false>(p, (1.0 / rn, 1.0 / ln), w);
        let y2 = solve2(s, &m, w2.0);
        let (nr, _) = step_back::<false>(p, (y2, [c64::new(0.0, 0.0); 2]), w);
        let inv = finite_inv(nr)?;
        normalize::<false>(p, (inv, 0.0), ud, w);
        return Some(None);
    }
    let w2 = step_out::<true>(p, (1.0 / rn, 1.0 / ln), w);
    let (y2r, y2l) = (solve2(s, &m, w2.0), solve2(&st, &mt, w2.1));
    let (nr, nl) = step_back::<true>(p, (y2r, y2l), w);
    let inv_r = finite_inv(nr)?;
    let inv_l = finite_inv(nl)?;
    Some(Some(normalize::<true>(p, (inv_r, inv_l), ud, w)))
}

#[inline(always)]
fn finite_inv(n: f64) -> Option<f64> {
    (n > 0.0 && n.is_finite()).then(|| 1.0 / n)
}

/// Pass 1: dⱼ⁻¹ = 1/(λⱼ − z) (held off the pole by `floor`), the start vectors
/// r̃ⱼ = τⱼ(Ũq)ⱼ and l̃ⱼ = τⱼ(hᵀW̃)ⱼ with τⱼ = −t dⱼ⁻¹ (at the pole sk itself
/// (Ũq)ₛ and (hᵀW̃)ₛ, i.e. τₛ = 1), M(z) = −Σ cⱼ dⱼ⁻¹, ‖r̃‖ and ‖l̃‖.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn start_pass(
    p: &Padded,
    z: c64,
    t: c64,
    sk: usize,
    floor: f64,
    (q, h): ([c64; 2], [c64; 2]),
    (rv, lv): (c64, c64),
    w: &mut Work,
) -> ([c64; 4], f64, f64) {
    let kp = p.kp;
    let f2 = floor * floor;
    let mut mr = [[0.0f64; L]; 4];
    let mut mi = [[0.0f64; L]; 4];
    let mut nr = [0.0f64; L];
    let mut nl = [0.0f64; L];
    for c in (0..kp).step_by(L) {
        let (lr, li) = (blk(&p.lam_re, c), blk(&p.lam_im, c));
        let (u0r, u0i, u1r, u1i) = (
            blk(&p.u_re[0], c),
            blk(&p.u_im[0], c),
            blk(&p.u_re[1], c),
            blk(&p.u_im[1], c),
        );
        let (w0r, w0i, w1r, w1i) = (
            blk(&p.w_re[0], c),
            blk(&p.w_im[0], c),
            blk(&p.w_re[1], c),
            blk(&p.w_im[1], c),
        );
        // One loop per quantity, each one lane-wise array operation: with a lane's
        // whole formula in one loop, LLVM's SLP vectorizer packed re/im pairs into xmm
        // registers instead of using 8 lanes (the expansion: 4.4 ms per pixel, not 2.4).
        let mut dr = [0.0f64; L];
        let mut di = [0.0f64; L];
        for l in 0..L {
            dr[l] = lr[l] - z.re;
            di[l] = li[l] - z.im;
        }
        for l in 0..L {
            let small = dr[l] * dr[l] + di[l] * di[l] < f2;
            dr[l] = if small { floor } else { dr[l] };
            di[l] = if small { floor } else { di[l] };
        }
        let mut ir = [0.0f64; L];
        let mut ii = [0.0f64; L];
        for l in 0..L {
            let inv = 1.0 / (dr[l] * dr[l] + di[l] * di[l]);
            ir[l] = dr[l] * inv;
            ii[l] = -di[l] * inv;
        }
        let mut tr = [0.0f64; L];
        let mut ti = [0.0f64; L];
        for l in 0..L {
            tr[l] = -(t.re * ir[l] - t.im * ii[l]);
        }
        for l in 0..L {
            ti[l] = -(t.re * ii[l] + t.im * ir[l]);
        }
        let mut pr = [0.0f64; L];
        let mut pi = [0.0f64; L];
        let mut hr = [0.0f64; L];
        let mut hi = [0.0f64; L];
        for l in 0..L {
            pr[l] = u0r[l] * q[0].re - u0i[l] * q[0].im + u1r[l] * q[1].re - u1i[l] * q[1].im;
        }
        for l in 0..L {
            pi[l] = u0r[l] * q[0].im + u0i[l] * q[0].re + u1r[l] * q[1].im + u1i[l] * q[1].re;
        }
        for l in 0..L {
            hr[l] = h[0].re * w0r[l] - h[0].im * w0i[l] + h[1].re * w1r[l] - h[1].im * w1i[l];
        }
        for l in 0..L {
            hi[l] = h[0].re * w0i[l] + h[0].im * w0r[l] + h[1].re * w1i[l] + h[1].im * w1r[l];
        }
        let mut rre = [0.0f64; L];
        let mut rim = [0.0f64; L];
        let mut lre = [0.0f64; L];
        let mut lim = [0.0f64; L];
        for l in 0..L {
            rre[l] = tr[l] * pr[l] - ti[l] * pi[l];
        }
        for l in 0..L {
            rim[l] = tr[l] * pi[l] + ti[l] * pr[l];
        }
        for l in 0..L {
            lre[l] = tr[l] * hr[l] - ti[l] * hi[l];
        }
        for l in 0..L {
            lim[l] = tr[l] * hi[l] + ti[l] * hr[l];
        }
        if sk >= c && sk < c + L {
            let l = sk - c;
            (rre[l], rim[l], lre[l], lim[l]) = (rv.re, rv.im, lv.re, lv.im);
        }
        for e in 0..4 {
            let (cr, ci) = (blk(&p.c[2 * e], c), blk(&p.c[2 * e + 1], c));
            for l in 0..L {
                mr[e][l] += cr[l] * ir[l] - ci[l] * ii[l];
                mi[e][l] += cr[l] * ii[l] + ci[l] * ir[l];
            }
        }
        for l in 0..L {
            nr[l] += rre[l] * rre[l] + rim[l] * rim[l];
            nl[l] += lre[l] * lre[l] + lim[l] * lim[l];
        }
        *blk_mut(&mut w.dinv.re, c) = ir;
        *blk_mut(&mut w.dinv.im, c) = ii;
        *blk_mut(&mut w.r.re, c) = rre;
        *blk_mut(&mut w.r.im, c) = rim;
        *blk_mut(&mut w.l.re, c) = lre;
        *blk_mut(&mut w.l.im, c) = lim;
    }
    // The partial sums leave the loop through an opaque identity, as in `cdot`.
    let (mr, mi) = (std::hint::black_box(mr), std::hint::black_box(mi));
    let (nr, nl) = (std::hint::black_box(nr), std::hint::black_box(nl));
    let m = std::array::from_fn(|e| -c64::new(red(&mr[e]), red(&mi[e])));
    (m, red(&nr).sqrt(), red(&nl).sqrt())
}

/// Pass 2, the inverse steps' way out: x = r̃/‖r̃‖ + 10⁻³g (the generic part on the
/// real side; l̃ likewise), D⁻¹x into `wr`/`wl`, and W̃D⁻¹x (right) and ŨᵀD⁻¹x
/// (left, with `BOTH`).
#[inline(always)]
fn step_out<const BOTH: bool>(
    p: &Padded,
    (irn, iln): (f64, f64),
    w: &mut Work,
) -> ([c64; 2], [c64; 2]) {
    let kp = p.kp;
    let mut acc = [[0.0f64; L]; 8];
    /// One side's block: x = v·inv + 10⁻³g (real part), D⁻¹x, and its inner products
    /// with the two rows `o` into `acc`.
    #[inline(always)]
    fn side(
        c: usize,
        (vr, vi): (&[f64; L], &[f64; L]),
        inv: f64,
        g: &[f64; L],
        (dr, di): (&[f64; L], &[f64; L]),
        (o_re, o_im): (&[Vec<f64>; 2], &[Vec<f64>; 2]),
        acc: &mut [[f64; L]],
    ) -> ([f64; L], [f64; L]) {
        let mut xr = [0.0f64; L];
        let mut xi = [0.0f64; L];
        for l in 0..L {
            let gl = g[l] * 1e-3;
            let (a, e) = (vr[l] * inv + gl, vi[l] * inv);
            xr[l] = dr[l] * a - di[l] * e;
            xi[l] = dr[l] * e + di[l] * a;
        }
        for a in 0..2 {
            let (or, oi) = (blk(&o_re[a], c), blk(&o_im[a], c));
            for l in 0..L {
                acc[2 * a][l] += or[l] * xr[l] - oi[l] * xi[l];
                acc[2 * a + 1][l] += or[l] * xi[l] + oi[l] * xr[l];
            }
        }
        (xr, xi)
    }
    for c in (0..kp).step_by(L) {
        let d = (blk(&w.dinv.re, c), blk(&w.dinv.im, c));
        let g = blk(&p.generic, c);
        let v = (blk(&w.r.re, c), blk(&w.r.im, c));
        let (xr, xi) = side(c, v, irn, g, d, (&p.w_re, &p.w_im), &mut acc[..4]);
        *blk_mut(&mut w.wr.re, c) = xr;
        *blk_mut(&mut w.wr.im, c) = xi;
        if BOTH {
            let v = (blk(&w.l.re, c), blk(&w.l.im, c));
            let (yr, yi) = side(c, v, iln, g, d, (&p.u_re, &p.u_im), &mut acc[4..]);
            *blk_mut(&mut w.wl.re, c) = yr;
            *blk_mut(&mut w.wl.im, c) = yi;
        }
    }
    let acc = std::hint::black_box(acc);
    let cx = |i: usize| c64::new(red(&acc[i]), red(&acc[i + 1]));
    ([cx(0), cx(2)], [cx(4), cx(6)])
}

/// The 2 × 2 part of an inverse step: (I − S̃M)⁻¹ S̃ w₂ (for the left step S̃ᵀ and Mᵀ).
#[inline(always)]
fn solve2(s: &[f64; 4], mt: &[c64; 4], w2: [c64; 2]) -> [c64; 2] {
    let zero = c64::new(0.0, 0.0);
    let one = c64::new(1.0, 0.0);
    let sw = [w2[0] * s[0] + w2[1] * s[1], w2[0] * s[2] + w2[1] * s[3]];
    let n = s_times(s, mt);
    let a = [one - n[0], -n[1], -n[2], one - n[3]];
    let mut det = det2(&a);
    if det == zero {
        // Exactly singular at an exact root: any tiny det gives the eigenvector's
        // direction (x is normalized).
        let size = a[0].norm() * a[3].norm() + a[1].norm() * a[2].norm();
        det = c64::new(f64::EPSILON * size.max(1e-300), 0.0);
    }
    [
        (a[3] * sw[0] - a[1] * sw[1]) / det,
        (a[0] * sw[1] - a[2] * sw[0]) / det,
    ]
}

/// Pass 3, the way back: r = D⁻¹x − D⁻¹Ũy₂ (left: through W̃ᵀ), and the norms.
#[inline(always)]
fn step_back<const BOTH: bool>(
    p: &Padded,
    (y2r, y2l): ([c64; 2], [c64; 2]),
    w: &mut Work,
) -> (f64, f64) {
    let kp = p.kp;
    let mut nr = [0.0f64; L];
    let mut nl = [0.0f64; L];
    #[inline(always)]
    fn side(
        c: usize,
        (b0r, b0i, b1r, b1i): (&[f64], &[f64], &[f64], &[f64]),
        y2: &[c64; 2],
        (dr, di): (&[f64; L], &[f64; L]),
        (wr, wi): (&[f64; L], &[f64; L]),
        n: &mut [f64; L],
    ) -> ([f64; L], [f64; L]) {
        let (b0r, b0i, b1r, b1i) = (blk(b0r, c), blk(b0i, c), blk(b1r, c), blk(b1i, c));
        let mut xr = [0.0f64; L];
        let mut xi = [0.0f64; L];
        for l in 0..L {
            let vr = b0r[l] * y2[0].re - b0i[l] * y2[0].im + b1r[l] * y2[1].re - b1i[l] * y2[1].im;
            let vi = b0r[l] * y2[0].im + b0i[l] * y2[0].re + b1r[l] * y2[1].im + b1i[l] * y2[1].re;
            xr[l] = wr[l] - (dr[l] * vr - di[l] * vi);
            xi[l] = wi[l] - (dr[l] * vi + di[l] * vr);
        }
        for l in 0..L {
            n[l] += xr[l] * xr[l] + xi[l] * xi[l];
        }
        (xr, xi)
    }
    for c in (0..kp).step_by(L) {
        let d = (blk(&w.dinv.re, c), blk(&w.dinv.im, c));
        let u = (
            &p.u_re[0][..],
            &p.u_im[0][..],
            &p.u_re[1][..],
            &p.u_im[1][..],
        );
        let (xr, xi) = side(c, u, &y2r, d, (blk(&w.wr.re, c), blk(&w.wr.im, c)), &mut nr);
        *blk_mut(&mut w.r.re, c) = xr;
        *blk_mut(&mut w.r.im, c) = xi;
        if BOTH {
            let wv = (
                &p.w_re[0][..],
                &p.w_im[0][..],
                &p.w_re[1][..],
                &p.w_im[1][..],
            );
            let (xr, xi) = side(
                c,
                wv,
                &y2l,
                d,
                (blk(&w.wl.re, c), blk(&w.wl.im, c)),
                &mut nl,
            );
            *blk_mut(&mut w.l.re, c) = xr;
            *blk_mut(&mut w.l.im, c) = xi;
        }
    }
    let (nr, nl) = (std::hint::black_box(nr), std::hint::black_box(nl));
    (red(&nr).sqrt(), red(&nl).sqrt())
}

/// Pass 4: r and (with `BOTH`) l scaled to unit norm, and [lᵀr, lᵀy₀, lᵀyb, lᵀud].
#[inline(always)]
fn normalize<const BOTH: bool>(
    p: &Padded,
    (inv_r, inv_l): (f64, f64),
    ud: &Parts,
    w: &mut Work,
) -> [c64; 4] {
    let kp = p.kp;
    let mut acc = [[0.0f64; L]; 8];
    for c in (0..kp).step_by(L) {
        let mut rr = *blk(&w.r.re, c);
        let mut ri = *blk(&w.r.im, c);
        for l in 0..L {
            rr[l] *= inv_r;
            ri[l] *= inv_r;
        }
        *blk_mut(&mut w.r.re, c) = rr;
        *blk_mut(&mut w.r.im, c) = ri;
        if BOTH {
            let mut lr = *blk(&w.l.re, c);
            let mut li = *blk(&w.l.im, c);
            for l in 0..L {
                lr[l] *= inv_l;
                li[l] *= inv_l;
            }
            *blk_mut(&mut w.l.re, c) = lr;
            *blk_mut(&mut w.l.im, c) = li;
            let others: [(&[f64; L], &[f64; L]); 4] = [
                (&rr, &ri),
                (blk(&p.y0_re, c), blk(&p.y0_im, c)),
                (blk(&p.yb_re, c), blk(&p.yb_im, c)),
                (blk(&ud.re, c), blk(&ud.im, c)),
            ];
            for (e, (or, oi)) in others.into_iter().enumerate() {
                for l in 0..L {
                    acc[2 * e][l] += lr[l] * or[l] - li[l] * oi[l];
                    acc[2 * e + 1][l] += lr[l] * oi[l] + li[l] * or[l];
                }
            }
        }
    }
    let acc = std::hint::black_box(acc);
    std::array::from_fn(|e| c64::new(red(&acc[2 * e]), red(&acc[2 * e + 1])))
}
