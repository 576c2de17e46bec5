// The per-particle loops of velocity Verlet (included by integration.cpp: once for
// the baseline x86-64 target, once each compiled for AVX2 and AVX-512). The same source, no fused
// multiply-add and no reordering, so both give the same bits; the AVX-512 copy only lets
// the compiler use 8-wide registers (the baseline build has SSE2, and GCC left the
// closing kick's max-reduction scalar there; docs/performance.md).
// The loop index is std::size_t: with a 32-bit index GCC cannot rule out wrap-around and
// vectorised the kick with gathers and scatters, slower than the scalar loop.
//
// Needs VerletArrays and next_move2 (integration.hpp).

// Half kick of the spins of particles [a, b) (when p.wx is set); with kClear the torques
// are then zeroed for the force pass that follows.
template <bool kClear>
[[gnu::always_inline]] inline void kick_spins(const VerletArrays& p, std::size_t a, std::size_t b, double h) {
  if (!p.wx) return;
  double* __restrict wx = p.wx;
  double* __restrict wy = p.wy;
  double* __restrict wz = p.wz;
  double* __restrict tx = p.tx;
  double* __restrict ty = p.ty;
  double* __restrict tz = p.tz;
  const double* __restrict ii = p.ii;
#pragma omp simd
  for (std::size_t i = a; i < b; ++i) {
    const double k = ii[i];
    wx[i] += h * tx[i] * k;
    wy[i] += h * ty[i] * k;
    wz[i] += h * tz[i] * k;
    if constexpr (kClear) {
      tx[i] = 0;
      ty[i] = 0;
      tz[i] = 0;
    }
  }
}

// Closing half kick of particles [a, b); returns the largest squared speed the next
// drift will move them with (v + h f / m, as open computes it): the step bound of the
// lists' skin check (Simulation::kick_slab). a2max gets the largest squared acceleration
// f / m (the margin that lets several steps share one sweep, Simulation::group_fits).
[[gnu::always_inline]] inline double kick(const VerletArrays& p, std::uint32_t a, std::uint32_t b, double h,
                                          double& a2max_out) {
  double* __restrict vx = p.vx;
  double* __restrict vy = p.vy;
  double* __restrict vz = p.vz;
  const double* __restrict fx = p.fx;
  const double* __restrict fy = p.fy;
  const double* __restrict fz = p.fz;
  const double* __restrict im = p.im;
  double u2max = 0, a2max = 0;
#pragma omp simd reduction(max : u2max, a2max)
  for (std::size_t i = a; i < b; ++i) {
    const double m = im[i];
    const double ax = fx[i] * m, ay = fy[i] * m, az = fz[i] * m;
    const double a2 = ax * ax + ay * ay + az * az;
    a2max = a2max > a2 ? a2max : a2;
    const double ux = vx[i] + h * fx[i] * m, uy = vy[i] + h * fy[i] * m, uz = vz[i] + h * fz[i] * m;
    vx[i] = ux;
    vy[i] = uy;
    vz[i] = uz;
    const double nx = ux + h * fx[i] * m, ny = uy + h * fy[i] * m, nz = uz + h * fz[i] * m;
    const double u2 = nx * nx + ny * ny + nz * nz;
    u2max = u2max > u2 ? u2max : u2;
  }
  kick_spins<false>(p, a, b, h);
  a2max_out = a2max;
  return u2max;
}

// The largest squared move from the list positions that the next opening kick and drift
// will give particles [a, b) (after their closing kick), with the very operations open
// will do (same bits): the exact skin check.
[[gnu::always_inline]] inline double next_moves(const VerletArrays& p, std::uint32_t a, std::uint32_t b, double dt,
                                                double h) {
  const double* __restrict x = p.x;
  const double* __restrict y = p.y;
  const double* __restrict z = p.z;
  const double* __restrict vx = p.vx;
  const double* __restrict vy = p.vy;
  const double* __restrict vz = p.vz;
  const double* __restrict fx = p.fx;
  const double* __restrict fy = p.fy;
  const double* __restrict fz = p.fz;
  const double* __restrict im = p.im;
  const double* __restrict xr = p.xr;
  const double* __restrict yr = p.yr;
  const double* __restrict zr = p.zr;
  double d2max = 0;
#pragma omp simd reduction(max : d2max)
  for (std::size_t i = a; i < b; ++i) {
    const double d2 =
        next_move2(x[i], y[i], z[i], vx[i], vy[i], vz[i], fx[i], fy[i], fz[i], im[i], xr[i], yr[i], zr[i], dt, h);
    d2max = d2max > d2 ? d2max : d2;
  }
  return d2max;
}

// Opening half kick and drift of particles [a, b); with kClear the forces (torques) are
// then set to the weight (zero) for the force pass that follows.
template <bool kClear>
[[gnu::always_inline]] inline void open(const VerletArrays& p, std::uint32_t a, std::uint32_t b, double dt,
                                        double h, double g) {
  double* __restrict x = p.x;
  double* __restrict y = p.y;
  double* __restrict z = p.z;
  double* __restrict vx = p.vx;
  double* __restrict vy = p.vy;
  double* __restrict vz = p.vz;
  double* __restrict fx = p.fx;
  double* __restrict fy = p.fy;
  double* __restrict fz = p.fz;
  const double* __restrict im = p.im;
#pragma omp simd
  for (std::size_t i = a; i < b; ++i) {
    const double m = im[i];
    vx[i] += h * fx[i] * m;
    vy[i] += h * fy[i] * m;
    vz[i] += h * fz[i] * m;
    x[i] += dt * vx[i];
    y[i] += dt * vy[i];
    z[i] += dt * vz[i];
    if constexpr (kClear) {
      fx[i] = 0;
      fy[i] = 0;
      fz[i] = -g / m;
    }
  }
  kick_spins<kClear>(p, a, b, h);
}
