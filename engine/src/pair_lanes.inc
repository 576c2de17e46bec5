// The lane pass's front end and the test entry's, on the Ops type O of the including
// namespace (no include guard: pair_lanes.cpp includes it once per target, after
// contact_law.inc, in that target's namespace and GCC target region).

// Lanes are consecutive listed contacts c = c_begin + k (k in [k_begin, k_end)).
template <bool kT, bool kR>
[[gnu::always_inline]] inline void pair_lanes(const LaneInputs& in, std::uint32_t c_begin, int k_begin, int k_end,
                                              LaneOut& b, const LawParams& P) {
  using V = typename O::V;
  using M = typename O::M;
  constexpr int W = O::width;
  for (int k = k_begin; k < k_end; k += W) {
    const std::uint32_t c = c_begin + static_cast<std::uint32_t>(k);
    const std::uint32_t* oi = in.owner + c;
    const std::uint32_t* pj = in.partner + c;
    const auto own = O::owners(oi);
    V dx = O::gather(in.x, pj) - O::gather_owner(in.x, own), dy = O::gather(in.y, pj) - O::gather_owner(in.y, own);
    const V dz = O::gather(in.z, pj) - O::gather_owner(in.z, own);
    if (in.periodic) {
      dx = O::sel(dx > O::splat(in.hx), dx - O::splat(in.lx), dx);
      dx = O::sel(dx < O::splat(-in.hx), dx + O::splat(in.lx), dx);
      dy = O::sel(dy > O::splat(in.hy), dy - O::splat(in.ly), dy);
      dy = O::sel(dy < O::splat(-in.hy), dy + O::splat(in.ly), dy);
    }
    const V ri = O::gather_owner(in.rad, own), rj = O::gather(in.rad, pj);
    const V zero = O::splat(0.0);
    const V reach = ri + rj;
    LawHistory<V> h;
    h.ovp = O::load(in.ho + c);
    // A lane group of listed contacts that are apart and were apart (most of a falling
    // cloud's): the law would give zeros and leave their (zero) history as it is.
    const V r = O::sqrt(dx * dx + dy * dy + dz * dz);
    const M live = O::mnot(O::mand(h.ovp <= zero, O::mnot(reach - r > zero)));
    if (!O::any(live)) {
      for (int l = 0; l < W; ++l) b.idle[k + l] = true;
      continue;
    }
    for (int l = 0; l < W; ++l) b.idle[k + l] = false;
    const V wxj = O::gather(in.wx, pj), wyj = O::gather(in.wy, pj), wzj = O::gather(in.wz, pj);
    const V wxi = O::gather_owner(in.wx, own), wyi = O::gather_owner(in.wy, own), wzi = O::gather_owner(in.wz, own);
    LawGeometry<V> g;
    law::pair_geometry<O>(dx, dy, dz, r, ri, rj, reach, O::gather(in.vx, pj) - O::gather_owner(in.vx, own),
                          O::gather(in.vy, pj) - O::gather_owner(in.vy, own),
                          O::gather(in.vz, pj) - O::gather_owner(in.vz, own), rj * wxj + ri * wxi,
                          rj * wyj + ri * wyi, rj * wzj + ri * wzi, g);
    if constexpr (kR) {
      g.wx = wxi - wxj;
      g.wy = wyi - wyj;
      g.wz = wzi - wzj;
    } else {
      g.wx = g.wy = g.wz = zero;
    }
    h.damp = O::load(in.hd + c);
    h.fx = O::load(in.hfx + c);
    h.fy = O::load(in.hfy + c);
    h.fz = O::load(in.hfz + c);
    if constexpr (kT) {
      h.sx = O::load(in.hsx + c);
      h.sy = O::load(in.hsy + c);
      h.sz = O::load(in.hsz + c);
    } else {
      h.sx = h.sy = h.sz = zero;
    }
    LawResult<V> res;
    // A first touch (rare: a branch in contact_law) also counts the contact's |v_n| and e
    // into this thread's tally.
    (contact_law<kT, O>)(P, g, h, res, [&](int l) {
      return counted_first_touch(*in.params, O::lane(g.vn, l), O::lane(g.rs, l),
                                 1.0 / (in.inv_mass[oi[l]] + in.inv_mass[pj[l]]), in.impacts, ImpactKind::pair);
    });
    O::store(b.Fx + k, res.Fx);
    O::store(b.Fy + k, res.Fy);
    O::store(b.Fz + k, res.Fz);
    O::store(b.dn + k, res.dn);
    if constexpr (kT) {
      O::store(b.ax + k, g.ny * res.tz - g.nz * res.ty);  // n x F_t
      O::store(b.ay + k, g.nz * res.tx - g.nx * res.tz);
      O::store(b.az + k, g.nx * res.ty - g.ny * res.tx);
      O::store(b.dtg + k, res.dtg);
      O::store(b.dsl + k, res.dsl);
      O::store(b.dst + k, res.dst);
      O::store(in.hsx + c, h.sx);
      O::store(in.hsy + c, h.sy);
      O::store(in.hsz + c, h.sz);
    }
    if constexpr (kR) {
      O::store(b.rx + k, res.rx);
      O::store(b.ry + k, res.ry);
      O::store(b.rz + k, res.rz);
      O::store(b.drl + k, res.drl);
    }
    O::store(in.hd + c, h.damp);
    O::store(in.ho + c, h.ovp);
    O::store(in.hfx + c, h.fx);
    O::store(in.hfy + c, h.fy);
    O::store(in.hfz + c, h.fz);
  }
}

// Contacts [c0, c0 + count): as many whole lanes as fit; returns how many were done.
template <bool kT, bool kR>
int run_lanes(const LaneInputs& in, std::uint32_t c0, int count, LaneOut& out, const LawParams& P) {
  const int done = count / O::width * O::width;
  pair_lanes<kT, kR>(in, c0, 0, done, out, P);
  return done;
}

// Staged wall contacts [k_begin, k_end) (whole lanes) through contact_law on O.
template <bool kT>
[[gnu::always_inline]] inline void wall_lanes(WallLanes& w, int k_begin, int k_end, const LawParams& P,
                                              const ContactParams& params, ImpactCounts* impacts) {
  using V = typename O::V;
  for (int k = k_begin; k < k_end; k += O::width) {
    LawGeometry<V> g;
    g.nx = O::load(w.nx + k); g.ny = O::load(w.ny + k); g.nz = O::load(w.nz + k);
    g.d = O::load(w.d + k);
    g.vx = O::load(w.vx + k); g.vy = O::load(w.vy + k); g.vz = O::load(w.vz + k);
    g.vn = O::load(w.vn + k);
    g.wx = O::load(w.wx + k); g.wy = O::load(w.wy + k); g.wz = O::load(w.wz + k);
    g.rs = O::load(w.rs + k);
    LawHistory<V> h{O::load(w.hd + k),  O::load(w.ho + k),  O::load(w.hfx + k), O::load(w.hfy + k),
                    O::load(w.hfz + k), O::load(w.hsx + k), O::load(w.hsy + k), O::load(w.hsz + k)};
    LawResult<V> r;
    (contact_law<kT, O>)(P, g, h, r, [&](int l) {
      return counted_first_touch(params, O::lane(g.vn, l), O::lane(g.rs, l), w.ms[k + l], impacts, ImpactKind::wall);
    });
    O::store(w.hd + k, h.damp); O::store(w.ho + k, h.ovp);
    O::store(w.hfx + k, h.fx); O::store(w.hfy + k, h.fy); O::store(w.hfz + k, h.fz);
    O::store(w.hsx + k, h.sx); O::store(w.hsy + k, h.sy); O::store(w.hsz + k, h.sz);
    O::store(w.Fx + k, r.Fx); O::store(w.Fy + k, r.Fy); O::store(w.Fz + k, r.Fz);
    O::store(w.tx + k, r.tx); O::store(w.ty + k, r.ty); O::store(w.tz + k, r.tz);
    O::store(w.rx + k, r.rx); O::store(w.ry + k, r.ry); O::store(w.rz + k, r.rz);
    O::store(w.dn + k, r.dn); O::store(w.dtg + k, r.dtg); O::store(w.dsl + k, r.dsl);
    O::store(w.dst + k, r.dst); O::store(w.drl + k, r.drl);
  }
}

template <bool kT>
int run_wall_lanes(WallLanes& w, int count, const LawParams& P, const ContactParams& params, ImpactCounts* impacts) {
  const int done = count / O::width * O::width;
  wall_lanes<kT>(w, 0, done, P, params, impacts);
  return done;
}

// Lanes [k, k + width) of the AoS contacts through contact_law on O.
template <bool kT>
[[gnu::always_inline]] inline void law_lanes(const ContactParams& p, const LawParams& P, std::size_t k, const ContactGeometry* g,
               ContactHistory* h, ContactResult* res) {
  using V = typename O::V;
  LawGeometry<V> lg;
  LawHistory<V> lh;
  for (int l = 0; l < O::width; ++l) {
    const ContactGeometry& a = g[k + l];
    const ContactHistory& b = h[k + l];
    O::set_lane(lg.nx, l, a.n.x); O::set_lane(lg.ny, l, a.n.y); O::set_lane(lg.nz, l, a.n.z);
    O::set_lane(lg.d, l, a.overlap);
    O::set_lane(lg.vx, l, a.v_rel.x); O::set_lane(lg.vy, l, a.v_rel.y); O::set_lane(lg.vz, l, a.v_rel.z);
    O::set_lane(lg.vn, l, a.v_n);
    O::set_lane(lg.wx, l, a.w_rel.x); O::set_lane(lg.wy, l, a.w_rel.y); O::set_lane(lg.wz, l, a.w_rel.z);
    O::set_lane(lg.rs, l, a.r_star);
    O::set_lane(lh.damp, l, b.damping_coeff);
    O::set_lane(lh.ovp, l, b.overlap_prev);
    O::set_lane(lh.fx, l, b.force_prev.x); O::set_lane(lh.fy, l, b.force_prev.y); O::set_lane(lh.fz, l, b.force_prev.z);
    O::set_lane(lh.sx, l, b.spring.x); O::set_lane(lh.sy, l, b.spring.y); O::set_lane(lh.sz, l, b.spring.z);
  }
  LawResult<V> lr;
  (contact_law<kT, O>)(P, lg, lh, lr, [&](int l) {
    const ContactGeometry& a = g[k + l];
    return stored_damping(p, a.v_n, a.r_star, a.m_star);
  });
  for (int l = 0; l < O::width; ++l) {
    ContactHistory& b = h[k + l];
    b.damping_coeff = O::lane(lh.damp, l);
    b.overlap_prev = O::lane(lh.ovp, l);
    b.force_prev = {O::lane(lh.fx, l), O::lane(lh.fy, l), O::lane(lh.fz, l)};
    b.spring = {O::lane(lh.sx, l), O::lane(lh.sy, l), O::lane(lh.sz, l)};
    ContactResult& r = res[k + l];
    r.force_on_j = {O::lane(lr.Fx, l), O::lane(lr.Fy, l), O::lane(lr.Fz, l)};
    r.tangential = {O::lane(lr.tx, l), O::lane(lr.ty, l), O::lane(lr.tz, l)};
    r.rolling_on_i = {O::lane(lr.rx, l), O::lane(lr.ry, l), O::lane(lr.rz, l)};
    r.dissipated_normal = O::lane(lr.dn, l);
    r.dissipated_tangential = O::lane(lr.dtg, l);
    r.dissipated_slip = O::lane(lr.dsl, l);
    r.dissipated_stiffness = O::lane(lr.dst, l);
    r.dissipated_rolling = O::lane(lr.drl, l);
  }
}

template <bool kT>
std::size_t law_run(const ContactParams& p, const LawParams& P, std::size_t count, const ContactGeometry* g,
                    ContactHistory* h, ContactResult* r) {
  std::size_t k = 0;
  for (; k + O::width <= count; k += O::width) law_lanes<kT>(p, P, k, g, h, r);
  return k;
}

