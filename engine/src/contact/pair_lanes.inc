// The particle-particle contact law over lanes of contacts (included twice by
// simulation.cpp: once for plain doubles, once for 8-wide AVX-512 vectors). The same
// expression tree runs on every lane in both copies and no operation is fused or
// reordered (no -ffast-math, no FP contraction), so both give the same bits; a test
// checks that (VectorKernels.SameBitsAsScalar).
//
// Needs, in the including namespace: V (double or an 8 x double vector), M (its mask
// type), splat(double), vsqrt(V), sel(M, V, V), mand(M, M), mnot(M), any(M), lane(V, int),
// set_lane(V&, int, double), load(const double*), store(double*, V), gather(const double*,
// const std::uint32_t*), owners(const std::uint32_t*) and gather_owner(const double*,
// Owners) (the owners' data of one lane group, which are sorted), and kWidth.
//
// Per lane this is contact_force<kT> of contact_law.hpp for Tsuji damping without
// rolling resistance (the cases the engine runs in bulk), with both of its branches
// (contact and release) evaluated and the right one selected:
// Lanes are consecutive listed contacts c = c_begin + k (k in [k_begin, k_end)): owner
// and partner data are gathered, the history is read and written in place, and the
// force on the partner, the torque arm n x F_t and the dissipation by channel go to
// out[k]. A listed contact that is apart and was apart comes out as zeros with its
// (zero) history unchanged. At a first touch, first_touch(v_n, R*, i, j) gives the
// damping coefficient.

template <bool kT, class FirstTouch>
[[gnu::always_inline]] inline void pair_lanes(const LaneInputs& in, std::uint32_t c_begin, int k_begin, int k_end,
                                              LaneOut& b, const LaneParams& P, FirstTouch&& first_touch) {
  for (int k = k_begin; k < k_end; k += kWidth) {
    const std::uint32_t c = c_begin + static_cast<std::uint32_t>(k);
    const std::uint32_t* oi = in.owner + c;
    const std::uint32_t* pj = in.partner + c;
    const Owners own = owners(oi);
    V dx = gather(in.x, pj) - gather_owner(in.x, own), dy = gather(in.y, pj) - gather_owner(in.y, own);
    const V dz = gather(in.z, pj) - gather_owner(in.z, own);
    if (in.periodic) {
      dx = sel(dx > splat(in.hx), dx - splat(in.lx), dx);
      dx = sel(dx < splat(-in.hx), dx + splat(in.lx), dx);
      dy = sel(dy > splat(in.hy), dy - splat(in.ly), dy);
      dy = sel(dy < splat(-in.hy), dy + splat(in.ly), dy);
    }
    const V ri = gather_owner(in.rad, own), rj = gather(in.rad, pj);
    const V reach = ri + rj;
    const V r2 = dx * dx + dy * dy + dz * dz;
    const V r = vsqrt(r2);
    const V ov = reach - r;
    const V zero = splat(0.0);
    const V ovp = load(in.ho + c);
    const M first = ovp <= zero, touching = ov > zero;
    // Eight listed contacts that are apart and were apart (most of a falling cloud's):
    // everything below would give zeros and leave their (zero) history as it is.
    const M live = mnot(mand(first, mnot(touching)));  // touching now, or touching before
    if (!any(live)) {
      for (double* o : {b.Fx, b.Fy, b.Fz, b.dn}) store(o + k, zero);
      if constexpr (kT)
        for (double* o : {b.ax, b.ay, b.az, b.dtg, b.dsl, b.dst}) store(o + k, zero);
      continue;
    }
    const V wsx = rj * gather(in.wx, pj) + ri * gather_owner(in.wx, own);
    const V wsy = rj * gather(in.wy, pj) + ri * gather_owner(in.wy, own);
    const V wsz = rj * gather(in.wz, pj) + ri * gather_owner(in.wz, own);
    const V dvx = gather(in.vx, pj) - gather_owner(in.vx, own), dvy = gather(in.vy, pj) - gather_owner(in.vy, own),
            dvz = gather(in.vz, pj) - gather_owner(in.vz, own);
    const V inv_r = splat(1.0) / r;
    const V nx = dx * inv_r, ny = dy * inv_r, nz = dz * inv_r;
    const V vrx = dvx - (wsy * nz - wsz * ny);
    const V vry = dvy - (wsz * nx - wsx * nz);
    const V vrz = dvz - (wsx * ny - wsy * nx);
    const V vn = vrx * nx + vry * ny + vrz * nz;
    const V rs = ri * rj / reach;
    V damp = load(in.hd + c);
    const M fresh = mand(first, touching);
    if (any(fresh)) [[unlikely]] {
      for (int l = 0; l < kWidth; ++l)
        if (lane_on(fresh, l)) set_lane(damp, l, first_touch(lane(vn, l), lane(rs, l), oi[l], pj[l]));
    }
    // Previous step: sqrt(R* d_prev), stored Hertz energy; history zero at a first touch.
    const V srp = sel(first, zero, vsqrt(rs * sel(first, zero, ovp)));
    const V en_before = sel(first, zero, splat(0.4) * (P.k43 * srp * ovp) * ovp);
    const V fpx = sel(first, zero, load(in.hfx + c)), fpy = sel(first, zero, load(in.hfy + c)),
            fpz = sel(first, zero, load(in.hfz + c));
    // Contact branch (garbage, never selected, on release lanes).
    const V d = ov;
    const V srd = vsqrt(rs * d);
    const V fel = P.k43 * srd * d;
    const V damping = damp * vsqrt(srd);
    V fn = fel + damping * (zero - vn);
    if (P.cut) fn = sel(fn < zero, zero, fn);
    V Fx = fn * nx, Fy = fn * ny, Fz = fn * nz;
    const V en_after = splat(0.4) * fel * d;
    V dn, dtg = zero, dsl, dst = zero, ax = zero, ay = zero, az = zero;
    V sx = zero, sy = zero, sz = zero;
    V dn_rel, dsl_rel = zero, dst_rel = zero;
    // Release branch: the last half step of work of the previous force, stored energy freed.
    const V fmx_r = splat(0.5) * fpx, fmy_r = splat(0.5) * fpy, fmz_r = splat(0.5) * fpz;
    const V work_r = (fmx_r * vrx + fmy_r * vry + fmz_r * vrz) * P.dt;
    if constexpr (kT) {
      const V sx0 = sel(first, zero, load(in.hsx + c)), sy0 = sel(first, zero, load(in.hsy + c)),
              sz0 = sel(first, zero, load(in.hsz + c));
      const V vtx = vrx - vn * nx, vty = vry - vn * ny, vtz = vrz - vn * nz;
      const V kt = P.k8g * srd;
      const V hokt = splat(0.5) / kt;
      const V inv_ktp = splat(1.0) / (P.k8g * srp);
      const V s2_old = sx0 * sx0 + sy0 * sy0 + sz0 * sz0;
      const V et_before = sel(first, zero, splat(0.5) * s2_old * inv_ktp);
      // Rotate into the tangent plane keeping the magnitude.
      const V sdn = sx0 * nx + sy0 * ny + sz0 * nz;
      V tx = sx0 - sdn * nx, ty = sy0 - sdn * ny, tz = sz0 - sdn * nz;
      const V s2p = tx * tx + ty * ty + tz * tz;
      const M rot = s2p > zero;
      const V f_rot = vsqrt(s2_old / s2p);
      tx = sel(rot, f_rot * tx, tx);
      ty = sel(rot, f_rot * ty, ty);
      tz = sel(rot, f_rot * tz, tz);
      // Unloading rescale.
      const M unload = mand(mnot(first), d < ovp);
      const V ratio = kt * inv_ktp;
      tx = sel(unload, ratio * tx, tx);
      ty = sel(unload, ratio * ty, ty);
      tz = sel(unload, ratio * tz, tz);
      dst = sel(unload, et_before - (tx * tx + ty * ty + tz * tz) * hokt, zero);
      // Incremental spring, dashpot, Coulomb cap.
      const V ktdt = kt * P.dt;
      tx = tx - ktdt * vtx;
      ty = ty - ktdt * vty;
      tz = tz - ktdt * vtz;
      const V gt = P.ratio_t * damping;
      V ftx = tx - gt * vtx, fty = ty - gt * vty, ftz = tz - gt * vtz;
      const V cap = P.mu * fn;
      const V ft2 = ftx * ftx + fty * fty + ftz * ftz;
      const M slide = ft2 > cap * cap;
      const V f_cap = cap / vsqrt(ft2);
      ftx = sel(slide, f_cap * ftx, ftx);
      fty = sel(slide, f_cap * fty, fty);
      ftz = sel(slide, f_cap * ftz, ftz);
      sx = sel(slide, ftx + gt * vtx, tx);
      sy = sel(slide, fty + gt * vty, ty);
      sz = sel(slide, ftz + gt * vtz, tz);
      dtg = gt * (vtx * vtx + vty * vty + vtz * vtz) * P.dt;
      Fx = Fx + ftx;
      Fy = Fy + fty;
      Fz = Fz + ftz;
      ax = ny * ftz - nz * fty;
      ay = nz * ftx - nx * ftz;
      az = nx * fty - ny * ftx;
      const V et_after = (sx * sx + sy * sy + sz * sz) * hokt;
      // book_work, tangential form.
      const V fmx = splat(0.5) * (fpx + Fx), fmy = splat(0.5) * (fpy + Fy), fmz = splat(0.5) * (fpz + Fz);
      const V work = (fmx * vrx + fmy * vry + fmz * vrz) * P.dt;
      const V fpn = fpx * nx + fpy * ny + fpz * nz;
      const V work_n = splat(0.5) * (fpn + fn) * vn * P.dt;
      dn = (zero - work_n) - (en_after - en_before);
      const V diss_t = (zero - (work - work_n)) - (et_after - et_before);
      dsl = diss_t - dst - dtg;
      // Release lanes.
      const V work_n_r = splat(0.5) * (fpn + zero) * vn * P.dt;
      dn_rel = (zero - work_n_r) - (zero - en_before);
      const V diss_t_r = (zero - (work_r - work_n_r)) - (zero - et_before);
      dst_rel = et_before;
      dsl_rel = diss_t_r - dst_rel;
    } else {
      const V fmx = splat(0.5) * (fpx + Fx), fmy = splat(0.5) * (fpy + Fy), fmz = splat(0.5) * (fpz + Fz);
      const V work = (fmx * vrx + fmy * vry + fmz * vrz) * P.dt;
      dn = (zero - work) - (en_after - en_before);
      dsl = zero;
      dn_rel = (zero - work_r) - (zero - en_before);
    }
    // Select the branch and write outputs and history.
    store(b.Fx + k, sel(touching, Fx, zero));
    store(b.Fy + k, sel(touching, Fy, zero));
    store(b.Fz + k, sel(touching, Fz, zero));
    store(b.dn + k, sel(touching, dn, dn_rel));
    if constexpr (kT) {
      store(b.ax + k, sel(touching, ax, zero));
      store(b.ay + k, sel(touching, ay, zero));
      store(b.az + k, sel(touching, az, zero));
      store(b.dtg + k, sel(touching, dtg, zero));
      store(b.dsl + k, sel(touching, dsl, dsl_rel));
      store(b.dst + k, sel(touching, dst, dst_rel));
      store(in.hsx + c, sel(touching, sx, zero));
      store(in.hsy + c, sel(touching, sy, zero));
      store(in.hsz + c, sel(touching, sz, zero));
    }
    store(in.hd + c, sel(touching, damp, zero));
    store(in.ho + c, sel(touching, d, zero));
    store(in.hfx + c, sel(touching, Fx, zero));
    store(in.hfy + c, sel(touching, Fy, zero));
    store(in.hfz + c, sel(touching, Fz, zero));
  }
}
