// What the three translation units of plant/native's library share: the plant handle, the
// helpers every loop calls, the C API's error convention (rifi_dynamics.cpp says why the
// library exists and how memory and errors work; rifi_contact.cpp and rifi_springs.cpp hold the
// single arm's surface contact and the dual arm's compliant grasp).
//
// Why three files: each loop instantiates its own Pinocchio algorithms, and one file with all of
// them would pass the ~500 lines a module is kept to; plant/native/__init__.py compiles the
// three at once (~90 s wall on two cores, ~150 s of CPU, ~3 GB of memory each) and links them
// into one library.
#pragma once

#include <pinocchio/multibody.hpp>
#include "rifi_model.hpp"
#include <pinocchio/algorithm/constrained-dynamics.hpp>

#include <Eigen/LU>

#include <cmath>
#include <exception>
#include <string>
#include <vector>

typedef Eigen::VectorXd Vec;
typedef Eigen::MatrixXd Mat;
typedef Eigen::Matrix<double, 6, Eigen::Dynamic> Mat6x;

// What rd_advance integrates: the constraint dynamics (the dual arm's rigid grasp, the single
// arm's weld: any CONTACT_6D constraints), the single arm's compliant surface, the dual arm's
// compliant grasp springs.
enum Kind { kConstraints = 0, kContact = 1, kSprings = 2 };

// plant/surface_contact.py's compliant surface (SurfaceContact._accel): the tool frame (a frame
// of the model, computeFrameJacobian needs one), the unit normal, n . p_surface, k and c.
struct Contact {
  pin::FrameIndex frame = 0;
  Eigen::Vector3d normal = Eigen::Vector3d::Zero();
  double offset = 0.0, k = 0.0, c = 0.0;
  Vec Jn;        // scratch: the normal row n^T J_v
  Mat6x J;       // scratch: the tool Jacobian (LOCAL_WORLD_ALIGNED)
};

// plant/dual_springs.py's grasp springs (GraspSprings._compliant_dv, dual_model's
// grasp_deflections and grasp_drift): each arm's tool frame (joint 6, placement) and the rod's
// grasp frame (the rod's joint, placement) or, clamped, its fixed pose in world.
struct Springs {
  pin::JointIndex tool_joint[2] = {0, 0}, grasp_joint[2] = {0, 0};
  pin::SE3 tool_place[2], grasp_place[2], fixed[2];
  bool free = true;       // the grasp frames move with the rod (else fixed in world)
  bool end_force = false; // the sensor spring alone: its force is end_force's (sensor_spring.py)
  Vec K, C;               // 12: the springs' stiffness and damping [arm 1, arm 2]
  Mat M, G, SG, A;        // scratch (nv x nv, 12 x nv, 12 x nv, nv x nv): no allocation a sub-step
  Vec e, Gv, w, s, hKGv, rhs, dv, f, vplus;
  Mat6x Jt, Jg;
  Eigen::PartialPivLU<Mat> lu;
};

struct Plant {
  pin::Model model;
  pin::Data *data = nullptr;
  PINOCCHIO_STD_VECTOR_WITH_EIGEN_ALLOCATOR(pin::RigidConstraintModel) cm;
  PINOCCHIO_STD_VECTOR_WITH_EIGEN_ALLOCATOR(pin::RigidConstraintData) cd;
  pin::ProximalSettings prox{1e-14, 0.0, 1};  // plant/_common.py PROX: one exact KKT solve
  int kind = kConstraints;
  int na = 0;                                 // the actuated joints: the first na of v (tau)
  bool free_object = true;                    // the rod's free flyer: q moves on SE(3)
  bool friction = false, flexible = false;
  Vec visc, mid, half;                        // plant/robot_model.py Friction
  double inv_v0 = 0.0;
  Vec K, D, Binv;                             // plant/flexible_joints.py FlexibleJoints
  std::vector<pin::JointIndex> frame_joint;   // frames of the link poses
  PINOCCHIO_STD_VECTOR_WITH_EIGEN_ALLOCATOR(pin::SE3) frame_placement;
  Contact contact;
  Springs springs;
  double *state[2] = {nullptr, nullptr};      // [q, v, theta, w], owned by Python
  double *tau = nullptr, *out = nullptr, *poses = nullptr, *qpose = nullptr;
  Vec q, v, qn, tau_full, a, a0, th, w;       // scratch
  ~Plant() { delete data; }
};

// The number of output values (plant/native/__init__.py N_OUT): the largest layout, the dual
// arm's [wrenches 12, drift, lambda_c or spring forces 12].
static const int kOut = 25;

extern thread_local std::string last_error;

// F(x) of Friction.__call__: (visc x + mid t) + half |t|, t = tanh(x * (1 / v0)), in that order.
inline double friction_of(const Plant &p, int j, double x) {
  const double t = std::tanh(x * p.inv_v0);
  return (p.visc[j] * x + p.mid[j] * t) + p.half[j] * std::fabs(t);
}

// tau_full[:na] = tau - F(v[:na]) (or tau): Friction.subtract_from and Friction.__call__ alike.
inline void held_torques(Plant &p) {
  for (int j = 0; j < p.na; j++)
    p.tau_full[j] = p.friction ? p.tau[j] - friction_of(p, j, p.v[j]) : p.tau[j];
}

// q = q (+) h v (rifi_dynamics.cpp).
void move(Plant &p, double h);
// A new pin::Data for the model (after a frame is added) with the constraints initialised.
void renew_data(Plant &p);
// The loops and their outputs of rifi_contact.cpp and rifi_springs.cpp (out: see each).
void advance_contact(Plant &p, int n, double h);
void advance_springs(Plant &p, int n, double h);
void springs_drift(Plant &p);

#define RD_API extern "C" __attribute__((visibility("default")))
#define RD_TRY try {
#define RD_CATCH(fail)                   \
  }                                      \
  catch (const std::exception &e) {      \
    last_error = e.what();               \
    return fail;                         \
  }                                      \
  catch (...) {                          \
    last_error = "unknown C++ exception"; \
    return fail;                         \
  }
