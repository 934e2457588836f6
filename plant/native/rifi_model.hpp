// A pin::Model rebuilt from the plain arrays plant/native/__init__.py model_arrays() takes from a
// Python pin.Model: shared by the plants' library (rifi_dynamics.cpp rd_create) and the
// controller's law (controllers/native/rifi_law.cpp), which link no libpinocchio and so cannot
// be handed the Python object itself.
#pragma once

#include <pinocchio/multibody.hpp>

#include <string>

namespace pin = pinocchio;

// A pin::SE3 from 12 doubles: 9 of R row-major, then 3 of p (plant/native/__init__.py _se3).
inline pin::SE3 se3(const double *x) {
  Eigen::Matrix3d R;
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) R(i, j) = x[3 * i + j];
  return pin::SE3(R, Eigen::Vector3d(x[9], x[10], x[11]));
}

// Joints 1..nj into m: parent, type (0-2 RX-RZ, 3 RevoluteUnaligned, 4-6 PX-PZ, 7
// PrismaticUnaligned, 8 FreeFlyer), axis 3, placement 12, inertia 13 (mass, lever 3, I 3x3
// row-major). The inertias are set as they are, not appended to a zero body, so that they are
// the Python model's to the bit. False, with err, for an unknown type code.
inline bool add_bodies(pin::Model &m, int nj, const int *parent, const int *type,
                       const double *axis, const double *place, const double *inertia,
                       std::string &err) {
  for (int i = 0; i < nj; i++) {
    const pin::SE3 M = se3(place + 12 * i);
    const Eigen::Vector3d ax(axis[3 * i], axis[3 * i + 1], axis[3 * i + 2]);
    const std::string name = "j" + std::to_string(i + 1);
    pin::JointIndex id;
    switch (type[i]) {
      case 0: id = m.addJoint(parent[i], pin::JointModelRX(), M, name); break;
      case 1: id = m.addJoint(parent[i], pin::JointModelRY(), M, name); break;
      case 2: id = m.addJoint(parent[i], pin::JointModelRZ(), M, name); break;
      case 3: id = m.addJoint(parent[i], pin::JointModelRevoluteUnaligned(ax), M, name); break;
      case 4: id = m.addJoint(parent[i], pin::JointModelPX(), M, name); break;
      case 5: id = m.addJoint(parent[i], pin::JointModelPY(), M, name); break;
      case 6: id = m.addJoint(parent[i], pin::JointModelPZ(), M, name); break;
      case 7: id = m.addJoint(parent[i], pin::JointModelPrismaticUnaligned(ax), M, name); break;
      case 8: id = m.addJoint(parent[i], pin::JointModelFreeFlyer(), M, name); break;
      default: err = "unknown joint type code " + std::to_string(type[i]); return false;
    }
    const double *I = inertia + 13 * i;
    Eigen::Matrix3d In;
    for (int r = 0; r < 3; r++)
      for (int s = 0; s < 3; s++) In(r, s) = I[4 + 3 * r + s];
    m.inertias[id] = pin::Inertia(I[0], Eigen::Vector3d(I[1], I[2], I[3]), In);
  }
  return true;
}
