// The sub-step loops of plant.dual_arm_object and plant.surface_contact in C++ (plant/native/__init__.py
// builds and loads them; DualArmObject.advance and SurfaceContact.step use them when built).
// This file: the model, the C API, the constraint dynamics loop (the dual arm's RIGID grasp, the
// single arm's weld) with rigid or flexible joints, the link poses; rifi_contact.cpp the single
// arm's compliant surface, rifi_springs.cpp the dual arm's compliant grasp; rifi_plant.hpp what
// they share.
//
// Why: a sub-step of the Python loop is ~10-35 us, of which Pinocchio's algorithms are a few;
// the rest is the interpreter around them (friction arrays, the binding's conversions,
// integrate, the small matrix products). Here the same Pinocchio templates run the whole loop,
// header-only: no libpinocchio and no boost.python are linked, so the model is rebuilt from
// plain arrays the Python side extracts from its pin.Model (rd_create). The operations and their
// order are the Python loop's (plant/dual_arm_object.py advance, plant/flexible_joints.py
// FlexibleJoints.advance, plant/robot_model.py Friction, plant/_common.py wrench_on_world, the
// drift of DualArmObject._drift, plant/poses.py frame_pose_list, plant/surface_contact.py
// SurfaceContact.step), so the numbers agree to rounding (np.tanh and OpenBLAS's matrix-vector
// products round differently from libm and Eigen; built with -ffp-contract=off so that no fused
// multiply-add changes the rest).
//
// Memory: the Python side owns every buffer shared with this code (numpy arrays, bound once by
// rd_bind: a ctypes pointer conversion costs ~1.4 us, so the hot calls pass a handle and ints).
// Two state buffers [q, v, theta, w]: rd_advance reads one and writes the other, so a failed
// step (non-finite) leaves the state it started from intact. No state is kept between calls
// beyond scratch data. Errors: C++ exceptions never cross the C API; rd_error() says what.
#include "rifi_plant.hpp"

#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>

#include <Eigen/LU>

thread_local std::string last_error;

// a = constraint dynamics at (q, v) with tau_full (DualArmObject._accel, SurfaceContact._accel).
static const Vec &accel(Plant &p) {
  return pin::constraintDynamics(p.model, *p.data, p.q, p.v, p.tau_full, p.cm, p.cd, p.prox);
}

// q = q (+) h v: pin.integrate on SE(3) with the free rod, else q + h v (revolute, prismatic).
void move(Plant &p, double h) {
  if (p.free_object) {
    pin::integrate(p.model, p.q, h * p.v, p.qn);
    p.q = p.qn;
  } else {
    p.q += h * p.v;
  }
}

void renew_data(Plant &p) {
  delete p.data;
  p.data = nullptr;
  p.data = new pin::Data(p.model);
  if (!p.cm.empty()) pin::initConstraintDynamics(p.model, *p.data, p.cm, p.cd);
}

// Rigid joints (DualArmObject.advance's loop, SurfaceContact.step's with the weld):
// semi-implicit Euler with tau - F(qd) held.
static void advance_rigid(Plant &p, int n, double h) {
  for (int s = 0; s < n; s++) {
    held_torques(p);
    p.v += h * accel(p);
    move(p, h);
  }
}

// The links' accelerations with spring torques s on the arms' joints (_link_accel, rigid grasp;
// flexible joints have no link friction: the friction is the motors').
static const Vec &link_accel(Plant &p, const Vec &s) {
  p.tau_full.head(p.na) = s;
  return accel(p);
}

// FlexibleJoints.advance, line by line (see its docstring for the scheme).
static void advance_flexible(Plant &p, int n, double h) {
  const int m = p.na, nv = p.model.nv;
  const Vec E = (p.K * h + p.D).eval();
  const Vec hE = (h * E).eval();
  Vec s_exp = (p.K.array() * (p.th - p.q.head(m)).array() +
               p.D.array() * (p.w - p.v.head(m)).array()).matrix();
  Mat P(nv, m);
  for (int j = 0; j < m; j++) {  // affine in s: unit differences are exact
    Vec e = s_exp;
    e[j] += 1.0;
    P.col(j) = link_accel(p, e);
  }
  p.a0 = link_accel(p, s_exp);  // last: sub-step 0's a0
  for (int j = 0; j < m; j++) P.col(j) -= p.a0;
  const Mat Parm = P.topRows(m);
  Mat A(m, m);
  for (int i = 0; i < m; i++)
    for (int j = 0; j < m; j++)
      A(i, j) = (i == j ? 1.0 : 0.0) + hE[i] * ((i == j ? p.Binv[i] : 0.0) + Parm(i, j));
  const Mat S = Eigen::PartialPivLU<Mat>(A).inverse();
  Vec dq(m), du(m), tau_m(m), a_m0(m), r(m), s_new(m), Ps(m), Pd(nv);  // no allocation below
  for (int i = 0; i < n; i++) {
    dq = p.th - p.q.head(m);
    du = p.w - p.v.head(m);
    s_exp = (p.K.array() * dq.array() + p.D.array() * du.array()).matrix();
    if (i) p.a0 = link_accel(p, s_exp);
    for (int j = 0; j < m; j++)
      tau_m[j] = p.friction ? p.tau[j] - friction_of(p, j, p.w[j]) : p.tau[j];
    a_m0 = (p.Binv.array() * tau_m.array()).matrix();
    Ps.noalias() = Parm * s_exp;
    r = ((p.K.array() * dq.array() + E.array() * du.array()) +
         hE.array() * ((a_m0 - p.a0.head(m)) + Ps).array()).matrix();
    s_new = S * r;
    if (i == n - 1) {
      p.a = link_accel(p, s_new);  // exact: also the last sub-step's constraint forces
    } else {
      Pd.noalias() = P * (s_new - s_exp);
      p.a = p.a0 + Pd;
    }
    p.v = p.v + h * p.a;
    p.w = p.w + h * (a_m0 - (p.Binv.array() * s_new.array()).matrix());
    move(p, h);
    p.th = p.th + h * p.w;
  }
}

// out = [wrench of constraint 0 (6), of constraint 1 (6), drift, lambda_c (6 nc)] after the last
// sub-step's constraint dynamics: wrench_on_world (-R f, -R m, R = oMc1's rotation) and _drift
// (the larger placement error norm).
static void constraint_outputs(Plant &p) {
  const Vec &lam = p.data->lambda_c;
  double drift2 = 0.0;
  const int nc = (int)p.cm.size();
  for (int c = 0; c < nc; c++) {
    const Eigen::Matrix3d &R = p.cd[c].oMc1.rotation();
    const double *l = lam.data() + 6 * c;
    double *o = p.out + 6 * c;
    for (int i = 0; i < 3; i++) {
      o[i] = -(R(i, 0) * l[0] + R(i, 1) * l[1] + R(i, 2) * l[2]);
      o[3 + i] = -(R(i, 0) * l[3] + R(i, 1) * l[4] + R(i, 2) * l[5]);
    }
    const Eigen::Matrix<double, 6, 1> e = p.cd[c].contact_placement_error.toVector();
    double s = e[0] * e[0];
    for (int i = 1; i < 6; i++) s = s + e[i] * e[i];
    drift2 = (c == 0 || s > drift2) ? s : drift2;  // Python's max(first, second)
  }
  p.out[12] = std::sqrt(drift2);
  for (int i = 0; i < 6 * nc; i++) p.out[13 + i] = lam[i];
}

static Plant *plant(void *h) { return (Plant *)h; }

RD_API const char *rd_version() { return PINOCCHIO_VERSION; }
RD_API const char *rd_error() { return last_error.c_str(); }

// The model (joints 1..nj: parent, type 0-2 RX-RZ, 3 RevoluteUnaligned, 4-6 PX-PZ,
// 7 PrismaticUnaligned, 8 FreeFlyer; axis 3; placement 12; inertia: mass, lever 3, I 3x3
// row-major), the armature (nv), gravity (3), nc CONTACT_6D constraints (at most 2), LOCAL,
// with Baumgarte gains (kp, kd) (plant/dual_model.py rigid_constraints, the weld of
// plant/surface_contact.py), and na, the actuated joints (the first na of v: 12 for two arms, 6
// for one). The bodies: rifi_model.hpp add_bodies.
RD_API void *rd_create(int nj, const int *parent, const int *type, const double *axis,
                       const double *place, const double *inertia, const double *armature,
                       const double *gravity, int nc, const int *cj1, const double *cp1,
                       const int *cj2, const double *cp2, double kp, double kd, int free_object,
                       int na) {
  RD_TRY
  if (nc > 2) {
    last_error = "at most 2 constraints (the output layout has room for two wrenches)";
    return nullptr;
  }
  Plant *p = new Plant();
  pin::Model &m = p->model;
  if (!add_bodies(m, nj, parent, type, axis, place, inertia, last_error)) {
    delete p;
    return nullptr;
  }
  for (int i = 0; i < m.nv; i++) m.armature[i] = armature[i];
  m.gravity.linear(Eigen::Vector3d(gravity[0], gravity[1], gravity[2]));
  for (int i = 0; i < nc; i++) {
    pin::RigidConstraintModel c(pin::CONTACT_6D, m, cj1[i], se3(cp1 + 12 * i), cj2[i],
                                se3(cp2 + 12 * i), pin::LOCAL);
    c.setBaumgarteCorrectorParameters(pin::BaumgarteCorrectorParametersTpl<double>(kp, kd));
    p->cm.push_back(c);
  }
  for (const auto &c : p->cm) p->cd.push_back(pin::RigidConstraintData(c));
  renew_data(*p);
  p->na = na;
  p->free_object = free_object != 0;
  p->q = Vec::Zero(m.nq);
  p->qn = Vec::Zero(m.nq);
  p->v = p->tau_full = p->a = p->a0 = Vec::Zero(m.nv);
  p->th = p->w = Vec::Zero(na);
  return p;
  RD_CATCH(nullptr)
}

// visc, mid, half: na each (Friction's arrays), inv_v0 its 1 / v0.
RD_API int rd_set_friction(void *h, const double *visc, const double *mid, const double *half,
                           double inv_v0) {
  Plant *p = plant(h);
  p->visc = Eigen::Map<const Vec>(visc, p->na);
  p->mid = Eigen::Map<const Vec>(mid, p->na);
  p->half = Eigen::Map<const Vec>(half, p->na);
  p->inv_v0 = inv_v0;
  p->friction = true;
  return 0;
}

RD_API int rd_set_flexible(void *h, const double *K, const double *D, const double *Binv) {
  Plant *p = plant(h);
  p->K = Eigen::Map<const Vec>(K, p->na);
  p->D = Eigen::Map<const Vec>(D, p->na);
  p->Binv = Eigen::Map<const Vec>(Binv, p->na);
  p->flexible = true;
  return 0;
}

// A frame of the link poses (rd_poses): its joint and placement.
RD_API int rd_add_frame(void *h, int joint, const double *place) {
  Plant *p = plant(h);
  p->frame_joint.push_back(joint);
  p->frame_placement.push_back(se3(place));
  return 0;
}

// state0, state1: nq + nv + 2 na each; tau: na; out: kOut; poses: 7 per frame; qpose: nq.
RD_API int rd_bind(void *h, double *state0, double *state1, double *tau, double *out,
                   double *poses, double *qpose) {
  Plant *p = plant(h);
  p->state[0] = state0;
  p->state[1] = state1;
  p->tau = tau;
  p->out = out;
  p->poses = poses;
  p->qpose = qpose;
  return 0;
}

// n sub-steps h from state[from] into state[1 - from]; 0, 1 if the result is not finite, -1 on
// an error (rd_error). out: constraint_outputs, or rifi_contact.cpp's, or rifi_springs.cpp's.
RD_API int rd_advance(void *h, int from, int n, double hs) {
  RD_TRY
  Plant *p = plant(h);
  const int nq = p->model.nq, nv = p->model.nv, na = p->na;
  const double *in = p->state[from];
  double *to = p->state[1 - from];
  p->q = Eigen::Map<const Vec>(in, nq);
  p->v = Eigen::Map<const Vec>(in + nq, nv);
  p->tau_full.setZero();
  int n_wrench = 12;
  if (p->kind == kContact) {
    advance_contact(*p, n, hs);
    n_wrench = 6;
  } else if (p->kind == kSprings) {
    advance_springs(*p, n, hs);
    springs_drift(*p);  // at the new q: grasp_drift's
  } else {
    if (p->flexible) {
      p->th = Eigen::Map<const Vec>(in + nq + nv, na);
      p->w = Eigen::Map<const Vec>(in + nq + nv + na, na);
      advance_flexible(*p, n, hs);
    } else {
      advance_rigid(*p, n, hs);
    }
    constraint_outputs(*p);
    n_wrench = 6 * (int)p->cm.size();
  }
  Eigen::Map<Vec>(to, nq) = p->q;
  Eigen::Map<Vec>(to + nq, nv) = p->v;
  Eigen::Map<Vec>(to + nq + nv, na) = p->th;
  Eigen::Map<Vec>(to + nq + nv + na, na) = p->w;
  bool finite = true;
  for (int i = 0; i < nq + nv + 2 * na; i++) finite = finite && std::isfinite(to[i]);
  for (int i = 0; i < n_wrench; i++) finite = finite && std::isfinite(p->out[i]);
  return finite ? 0 : 1;
  RD_CATCH(-1)
}

// poses = [p, quat xyzw] of each frame in world at q = state[from] (from = 2: qpose), qw >= 0:
// forwardKinematics, oMi * placement (updateFramePlacement), the quaternion of SE3ToXYZQUATtuple.
RD_API int rd_poses(void *h, int from) {
  RD_TRY
  Plant *p = plant(h);
  const double *q = from == 2 ? p->qpose : p->state[from];
  p->q = Eigen::Map<const Vec>(q, p->model.nq);
  pin::forwardKinematics(p->model, *p->data, p->q);
  for (size_t f = 0; f < p->frame_joint.size(); f++) {
    const pin::SE3 M = p->data->oMi[p->frame_joint[f]] * p->frame_placement[f];
    const Eigen::Quaterniond Q(M.rotation());
    double *o = p->poses + 7 * f;
    const double sign = Q.w() < 0.0 ? -1.0 : 1.0;  // an exact negation, as the Python's
    for (int i = 0; i < 3; i++) o[i] = M.translation()[i];
    o[3] = sign * Q.x();
    o[4] = sign * Q.y();
    o[5] = sign * Q.z();
    o[6] = sign * Q.w();
  }
  return 0;
  RD_CATCH(-1)
}

RD_API void rd_destroy(void *h) { delete plant(h); }
