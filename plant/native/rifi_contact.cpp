// The single arm's COMPLIANT surface (plant/surface_contact.py SurfaceContact, contact_model
// "compliant" with a rigid sensor and rigid joints): its sub-step loop (SurfaceContact.step)
// and the contact wrench of the last sub-step (_contact_wrench). The weld is the constraint
// loop of rifi_dynamics.cpp with one CONTACT_6D constraint; every other case of the single arm
// (point, a series or sensor spring, flexible joints) stays in the Python loop.
//
// Why: at a contact stiffness of 1e9 N/m the default sub-step is ~20 us, 244 sub-steps a 5 ms
// step; a Python sub-step is ~10 us, of which computeFrameJacobian and aba are ~1.5.
//
// The operations and their order are _accel's: n . J_v and n . p with n's components in order
// (exact for an axis-aligned normal, the scenarios' (0, 0, 1): its zero products and sums are
// exact, whatever order numpy's BLAS takes), J_n v summed left to right (OpenBLAS's ddot may
// differ by an ulp), fn = max(k d + c d', 0) when d > 0, aba with tau - F(qd) + J_n fn.
#include "rifi_plant.hpp"

#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/frames.hpp>

// qdd of one sub-step (SurfaceContact._accel, kind "compliant"); keeps fn and the touch flag.
static const Vec &contact_accel(Plant &p, double &fn, bool &touch) {
  Contact &c = p.contact;
  const int nv = p.model.nv;
  held_torques(p);  // tau_eff = tau - F(qd), in tau_full
  c.J.setZero();    // the binding's Jacobian starts at zero too
  pin::computeFrameJacobian(p.model, *p.data, p.q, c.frame, pin::LOCAL_WORLD_ALIGNED, c.J);
  const Eigen::Vector3d &n = c.normal;
  for (int j = 0; j < nv; j++) c.Jn[j] = (n[0] * c.J(0, j) + n[1] * c.J(1, j)) + n[2] * c.J(2, j);
  const Eigen::Vector3d &tip = p.data->oMf[c.frame].translation();
  const double gap = ((n[0] * tip[0] + n[1] * tip[1]) + n[2] * tip[2]) - c.offset;  // > 0: above
  double gap_dot = c.Jn[0] * p.v[0];
  for (int j = 1; j < nv; j++) gap_dot = gap_dot + c.Jn[j] * p.v[j];
  const double d = -gap, d_dot = -gap_dot;  // penetration and its rate
  fn = d > 0 ? c.k * d + c.c * d_dot : 0.0;
  fn = 0.0 > fn ? 0.0 : fn;  // Python's max(fn, 0.0): unilateral, never pulls (keeps -0.0, NaN)
  touch = d > 0;
  for (int j = 0; j < nv; j++) p.tau_full[j] = p.tau_full[j] + c.Jn[j] * fn;  // eq. 1, f~ = -fn n
  return pin::aba(p.model, *p.data, p.q, p.v, p.tau_full);
}

// n sub-steps of semi-implicit Euler (v += h a(q, v); q += h v); out = [wrench on the surface
// (6: -fn n, 0), 0 (6), in_contact (1 or 0), fn] of the last sub-step.
void advance_contact(Plant &p, int n, double h) {
  double fn = 0.0;
  bool touch = false;
  for (int s = 0; s < n; s++) {
    p.v += h * contact_accel(p, fn, touch);
    move(p, h);
  }
  const Eigen::Vector3d &nrm = p.contact.normal;
  for (int i = 0; i < 3; i++) {
    p.out[i] = -fn * nrm[i];  // np.concatenate([-fn * normal, zeros(3)])
    p.out[3 + i] = 0.0;
  }
  p.out[12] = touch ? 1.0 : 0.0;
  p.out[13] = fn;
}

// The compliant surface on a plant of rd_create (no constraints): the tool frame (its joint
// and placement, 12), the unit normal (3), n . p_surface, k (N/m) and c (N s/m).
RD_API int rd_set_contact(void *h, int joint, const double *place, const double *normal,
                          double offset, double k, double c) {
  RD_TRY
  Plant *p = (Plant *)h;
  Contact &ct = p->contact;
  ct.frame = p->model.addFrame(pin::Frame("rifi_contact_tool", joint, se3(place), pin::OP_FRAME),
                               false);  // no inertia appended: the bodies stay the Python model's
  renew_data(*p);
  ct.normal = Eigen::Vector3d(normal[0], normal[1], normal[2]);
  ct.offset = offset;
  ct.k = k;
  ct.c = c;
  ct.Jn = Vec::Zero(p->model.nv);
  ct.J = Mat6x::Zero(6, p->model.nv);
  p->kind = kContact;
  return 0;
  RD_CATCH(-1)
}
