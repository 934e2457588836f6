// The dual arm's COMPLIANT grasp (plant/dual_springs.py GraspSprings._compliant_dv with rigid
// sensors, or the sensor spring alone on the rigid grasp; rigid joints, free or clamped rod):
// its sub-step loop (DualArmObject.advance), the grasp wrenches of the last sub-step and the
// drift at the new q (plant/dual_model.py grasp_drift). Series sensors (SeriesSpring) and
// flexible joints stay in the Python loop.
//
// Why: a Python sub-step is ~35 us (computeAllTerms ~4 of it; the rest the frame Jacobians
// through the binding, log3, the small numpy products, np.linalg.solve's overhead).
//
// The operations are implicit_spring_dv's (plant/sensor_spring.py) in its order: elementwise
// products and sums alike, so bit for bit; the matrix products (G v, G^T S G, G^T x, R log3)
// are Eigen's here and OpenBLAS's in numpy (other summation orders, and OpenBLAS's kernels use
// fused multiply-adds), and the solve is Eigen's LU with partial pivoting where numpy calls
// LAPACK's dgesv: the same factorisation (row pivoting on the largest |a|), in another order
// of the eliminations (OpenBLAS's getrf is recursive, blocked), so the two agree to rounding,
// amplified by the condition of A = M + G^T (h C + h^2 K) G (tests/test_native_contact.py
// states the measured differences).
#include "rifi_plant.hpp"

#include <pinocchio/algorithm/compute-all-terms.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/spatial.hpp>  // log3, log6

// grasp_deflections: e (12) = [p_g - p_t, R_t log3(R_t^T R_g)] per arm, G (12 x nv) their
// Jacobians (J_g - J_t, or -J_t clamped), from data after computeAllTerms.
static void deflections(Plant &p) {
  Springs &s = p.springs;
  pin::Data &d = *p.data;
  for (int i = 0; i < 2; i++) {
    const pin::SE3 Mt = d.oMi[s.tool_joint[i]] * s.tool_place[i];  // updateFramePlacement
    s.Jt.setZero();  // getFrameJacobian's binding starts at zero
    pin::getFrameJacobian(p.model, d, s.tool_joint[i], s.tool_place[i], pin::LOCAL_WORLD_ALIGNED,
                          s.Jt);
    pin::SE3 Mg;
    if (s.free) {
      Mg = d.oMi[s.grasp_joint[i]] * s.grasp_place[i];
      s.Jg.setZero();
      pin::getFrameJacobian(p.model, d, s.grasp_joint[i], s.grasp_place[i],
                            pin::LOCAL_WORLD_ALIGNED, s.Jg);
      s.G.middleRows<6>(6 * i) = s.Jg - s.Jt;
    } else {
      Mg = s.fixed[i];
      s.G.middleRows<6>(6 * i) = -s.Jt;
    }
    const Eigen::Matrix3d Rt = Mt.rotation();
    s.e.segment<3>(6 * i) = Mg.translation() - Mt.translation();
    const Eigen::Matrix3d Rrel = Rt.transpose() * Mg.rotation();
    const Eigen::Vector3d r = pin::log3(Rrel);
    s.e.segment<3>(6 * i + 3) = Rt * r;
  }
}

// The velocity increment of one linearly implicit sub-step (_compliant_dv, implicit_spring_dv):
// (M + G^T (h C + h^2 K) G) dv = h (f - G^T (w + h K G v)), w = K e + C G v, f = tau - F - nle.
static const Vec &springs_dv(Plant &p, double h) {
  Springs &s = p.springs;
  const int nv = p.model.nv;
  held_torques(p);  // tau_full[:12] = tau - F(qd[:12])
  pin::computeAllTerms(p.model, *p.data, p.q, p.v);
  s.M = p.data->M;  // its upper triangle; the lower one from it (UpperToFull)
  for (int j = 0; j < nv; j++)
    for (int i = j + 1; i < nv; i++) s.M(i, j) = s.M(j, i);
  deflections(p);
  s.Gv.noalias() = s.G * p.v;
  s.w = (s.K.array() * s.e.array() + s.C.array() * s.Gv.array()).matrix();
  s.f = p.tau_full - p.data->nle;
  s.s = (h * s.C.array() + (h * h) * s.K.array()).matrix();
  s.SG = s.s.asDiagonal() * s.G;  // (...)[:, None] * G: each row scaled, exact
  s.A.noalias() = s.G.transpose() * s.SG;
  s.A = s.M + s.A;
  s.hKGv = (s.w.array() + (h * s.K.array()) * s.Gv.array()).matrix();  // w + h K G v
  s.rhs.noalias() = s.G.transpose() * s.hKGv;
  s.rhs = h * (s.f - s.rhs);
  s.lu.compute(s.A);
  s.dv = s.lu.solve(s.rhs);
  if (s.end_force) {  // the sensor reads the force of the sub-step (end_force)
    s.vplus = p.v + s.dv;
    s.Gv.noalias() = s.G * s.vplus;
    s.w = (s.K.array() * (s.e.array() + h * s.Gv.array()) + s.C.array() * s.Gv.array()).matrix();
  }
  return s.dv;
}

// n sub-steps: v += dv; q = q (+) h v (DualArmObject.advance); out = [wrenches (12: -w, what
// each end effector exerts on the rod), drift (springs_drift), the springs' w (12)].
void advance_springs(Plant &p, int n, double h) {
  for (int i = 0; i < n; i++) {
    p.v += springs_dv(p, h);
    move(p, h);
  }
  for (int i = 0; i < 12; i++) {
    p.out[i] = -p.springs.w[i];
    p.out[13 + i] = p.springs.w[i];
  }
}

// out[12] = max over the grasps of |log6(tool^-1 grasp)| at q (grasp_drift: forwardKinematics,
// the two placements, actInv, log6; the norm's sum of squares left to right).
void springs_drift(Plant &p) {
  Springs &s = p.springs;
  pin::Data &d = *p.data;
  pin::forwardKinematics(p.model, d, p.q);
  double drift = 0.0;
  for (int i = 0; i < 2; i++) {
    const pin::SE3 Mt = d.oMi[s.tool_joint[i]] * s.tool_place[i];
    const pin::SE3 Mg = s.free ? pin::SE3(d.oMi[s.grasp_joint[i]] * s.grasp_place[i]) : s.fixed[i];
    const Eigen::Matrix<double, 6, 1> x = pin::log6(Mt.actInv(Mg)).toVector();
    double ss = x[0] * x[0];
    for (int k = 1; k < 6; k++) ss = ss + x[k] * x[k];
    const double norm = std::sqrt(ss);
    drift = norm > drift ? norm : drift;  // Python's max(d, norm)
  }
  p.out[12] = drift;
}

// The grasp springs on a plant of rd_create (no constraints): per arm the tool frame's joint
// and placement (12), the grasp frame's (the rod's joint and placement, free) and the fixed
// grasp pose in world (clamped), K and C (12 each), free, end_force (the sensor spring alone).
RD_API int rd_set_springs(void *h, const int *tool_joint, const double *tool_place,
                          const int *grasp_joint, const double *grasp_place, const double *fixed,
                          const double *K, const double *C, int free, int end_force) {
  RD_TRY
  Plant *p = (Plant *)h;
  Springs &s = p->springs;
  const int nv = p->model.nv;
  for (int i = 0; i < 2; i++) {
    s.tool_joint[i] = tool_joint[i];
    s.grasp_joint[i] = grasp_joint[i];
    s.tool_place[i] = se3(tool_place + 12 * i);
    s.grasp_place[i] = se3(grasp_place + 12 * i);
    s.fixed[i] = se3(fixed + 12 * i);
  }
  s.free = free != 0;
  s.end_force = end_force != 0;
  s.K = Eigen::Map<const Vec>(K, 12);
  s.C = Eigen::Map<const Vec>(C, 12);
  s.M = s.A = Mat::Zero(nv, nv);
  s.G = s.SG = Mat::Zero(12, nv);
  s.e = s.Gv = s.w = s.s = s.hKGv = Vec::Zero(12);
  s.rhs = s.dv = s.f = s.vplus = Vec::Zero(nv);
  s.Jt = s.Jg = Mat6x::Zero(6, nv);
  s.lu = Eigen::PartialPivLU<Mat>(nv);
  p->kind = kSprings;
  return 0;
  RD_CATCH(-1)
}
