// The impedance law of one arm at one sample, compiled: a CPython extension module
// (controllers.native loads it; controllers/impedance.py's ArmController calls it).
//
// What it computes is controllers/impedance.py's _law for the kappa form with the ratios
// (M = kappa J^-T D_bar J^-1, B = b M, K = k M: the section V set-up and the FMU's default) and a
// diagonal D_bar, once the trajectory is running and eq. 8 has a history (from the second
// sample on): the time-delay estimate (eq. 8, controllers/tde.py velocity_and_estimate), the
// nominal kinematics (one forwardKinematics with (q, qd, 0), the frame's placement, Jacobian and
// classical acceleration), the internal force of eqs. 14-17 (controllers/internal_force.py
// arm_internal_floats), the law of eqs. 11, 18, 19 (24 in single mode) and the saturation, in the
// Python law's operations and order. Everything else (the first sample, the other forms of M, a
// full D_bar, the trajectory, the checks of the inputs, the errors) stays in Python, which is the
// reference; tests/test_native_law.py holds the two to rounding (Eigen's LU against LAPACK's,
// Eigen's small products against OpenBLAS's).
//
// Why: the Python law is ~20 us a sample, of which Pinocchio's kinematics are ~3; the rest is the
// interpreter and numpy's per-call cost on 6-vectors. A CPython extension (not ctypes) because
// the inputs are Python lists of floats and the outputs must be: a ctypes call converting them
// costs ~5 us by itself, METH_FASTCALL and PyFloat_AS_DOUBLE a few tens of nanoseconds a number.
//
// State: the history of eq. 8 (q_{k-1}, q_{k-2}, c = q_{k-2} - 2 q_{k-1}, tau_{k-1}) lives here
// while the compiled law runs; controllers/impedance.py moves it to and from its Python
// estimator (history / set_history) when the Python law takes a sample or the state is saved.
// law() keeps the sample's q and tau pending; commit() makes them history, as
// TimeDelayEstimator.update does.
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "../../plant/native/rifi_model.hpp"

#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/spatial.hpp>  // log3

#include <Eigen/LU>

#include <cmath>
#include <cstring>
#include <new>
#include <string>

typedef Eigen::Matrix<double, 6, 1> V6;
typedef Eigen::Matrix<double, 6, 6> M6;
typedef Eigen::Matrix<double, 6, Eigen::Dynamic> M6x;
typedef Eigen::VectorXd VX;

struct LawObject {
  PyObject_HEAD
  pin::Model *model;
  pin::Data *data;
  pin::FrameIndex fid;
  bool dual;
  int arm_index;
  double inv_h;
  double b, k;                        // the ratios: M^-1 B = b I, M^-1 K = k I
  double Dh2[6], Dik[6], D[6], tau_max[6];   // D_bar / h^2, D_bar^-1 / kappa, D_bar, saturation
  double det_pass, tol;               // controllers/impedance.py _solve's thresholds
  Eigen::Vector3d p_g;                // the grasp (RigidGrasp): object origin in the tool frame
  Eigen::Matrix3d R_g;
  double q1[6], q2[6], c[6], tau1[6]; // the history of eq. 8
  double pq[6], ptau[6];              // the pending sample (law, then commit)
  bool pending;
  double tau_demand[6], ee_pose[7];   // of the last law(): evaluate()'s extra diagnostics
  VX qv, qdv, zero;                   // scratch
  M6x J;
};

// n doubles of a Python object into out: a list or tuple of floats (the FMU's lists: the fast
// case), else anything with a C-contiguous float64 buffer (a numpy array), else any sequence of
// numbers. False with a Python error set.
static bool read(PyObject *o, double *out, Py_ssize_t n, const char *name) {
  if (PyList_CheckExact(o) || PyTuple_CheckExact(o)) {
    const Py_ssize_t len = PySequence_Fast_GET_SIZE(o);
    if (len != n) {
      PyErr_Format(PyExc_ValueError, "%s: %zd numbers expected, got %zd", name, n, len);
      return false;
    }
    PyObject **items = PySequence_Fast_ITEMS(o);
    for (Py_ssize_t i = 0; i < n; i++) {
      PyObject *x = items[i];
      if (PyFloat_CheckExact(x)) {
        out[i] = PyFloat_AS_DOUBLE(x);
      } else {
        out[i] = PyFloat_AsDouble(x);
        if (out[i] == -1.0 && PyErr_Occurred()) return false;
      }
    }
    return true;
  }
  // a float64 buffer of n numbers, C order, however strided (a transposed rotation matrix)
  Py_buffer view;
  if (PyObject_GetBuffer(o, &view, PyBUF_RECORDS_RO) == 0) {
    bool ok = view.format && std::string(view.format) == "d" && view.len == n * 8 &&
              view.ndim >= 1 && view.ndim <= 2;
    if (ok) {
      const Py_ssize_t rows = view.ndim == 2 ? view.shape[0] : 1;
      const Py_ssize_t cols = view.shape[view.ndim - 1];
      const Py_ssize_t rs = view.ndim == 2 ? view.strides[0] : 0, cs = view.strides[view.ndim - 1];
      for (Py_ssize_t r = 0; r < rows; r++)
        for (Py_ssize_t c = 0; c < cols; c++)
          std::memcpy(out + r * cols + c, (const char *)view.buf + r * rs + c * cs, sizeof(double));
    }
    PyBuffer_Release(&view);
    if (ok) return true;
  }
  PyErr_Clear();
  PyObject *seq = PySequence_Fast(o, name);
  if (!seq) return false;
  const bool ok = read(seq, out, n, name);
  Py_DECREF(seq);
  return ok;
}

static PyObject *list_of(const double *x, int n) {
  PyObject *l = PyList_New(n);
  if (!l) return nullptr;
  for (int i = 0; i < n; i++) {
    PyObject *f = PyFloat_FromDouble(x[i]);
    if (!f) {
      Py_DECREF(l);
      return nullptr;
    }
    PyList_SET_ITEM(l, i, f);
  }
  return l;
}

// --- construction ---------------------------------------------------------------------------------

static void law_dealloc(LawObject *self) {
  delete self->data;
  delete self->model;
  self->J.~M6x();
  self->qv.~VX();
  self->qdv.~VX();
  self->zero.~VX();
  Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *law_new(PyTypeObject *type, PyObject *, PyObject *) {
  LawObject *self = (LawObject *)type->tp_alloc(type, 0);
  if (!self) return nullptr;
  self->model = nullptr;
  self->data = nullptr;
  new (&self->J) M6x();
  new (&self->qv) VX();
  new (&self->qdv) VX();
  new (&self->zero) VX();
  self->pending = false;
  return (PyObject *)self;
}

// Law(nj, parent, type, axis, place, inertia, frame_joint, frame_place, dual, arm_index, h,
//     p_g, R_g, det_pass, tol): the arrays as bytes-like objects (numpy arrays: int32 for parent
// and type, float64 else; plant/native/__init__.py model_arrays), the tool frame by its joint and
// placement (12), the grasp (3 and 9, row-major).
static int law_init(LawObject *self, PyObject *args, PyObject *) {
  int nj, fjoint, dual, arm_index;
  Py_buffer parent, type, axis, place, inertia, fplace, pg, Rg;
  double h, det_pass, tol;
  if (!PyArg_ParseTuple(args, "iy*y*y*y*y*iy*iidy*y*dd", &nj, &parent, &type, &axis, &place,
                        &inertia, &fjoint, &fplace, &dual, &arm_index, &h, &pg, &Rg, &det_pass,
                        &tol))
    return -1;
  int rc = 0;
  try {
    const bool sizes = parent.len == nj * 4 && type.len == nj * 4 && axis.len == nj * 24 &&
                       place.len == nj * 96 && inertia.len == nj * 104 && fplace.len == 96 &&
                       pg.len == 24 && Rg.len == 72;
    if (!sizes) {
      PyErr_SetString(PyExc_ValueError, "Law: array sizes do not match nj");
      rc = -1;
    } else {
      delete self->data;
      delete self->model;
      self->data = nullptr;
      self->model = new pin::Model();
      std::string err;
      if (!add_bodies(*self->model, nj, (const int *)parent.buf, (const int *)type.buf,
                      (const double *)axis.buf, (const double *)place.buf,
                      (const double *)inertia.buf, err)) {
        PyErr_SetString(PyExc_ValueError, err.c_str());
        rc = -1;
      } else {
        pin::Model &m = *self->model;
        if (m.nv != 6 || m.nq != 6) {
          PyErr_SetString(PyExc_ValueError, "Law: the arm must have 6 joints of one coordinate");
          rc = -1;
        } else {
          self->fid = m.addFrame(pin::Frame("tool", fjoint, se3((const double *)fplace.buf),
                                            pin::OP_FRAME));
          self->data = new pin::Data(m);
          self->dual = dual != 0;
          self->arm_index = arm_index;
          self->inv_h = 1.0 / h;
          self->det_pass = det_pass;
          self->tol = tol;
          const double *p = (const double *)pg.buf, *R = (const double *)Rg.buf;
          self->p_g = Eigen::Vector3d(p[0], p[1], p[2]);
          for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) self->R_g(i, j) = R[3 * i + j];
          self->qv = self->qdv = self->zero = VX::Zero(6);
          self->J = M6x::Zero(6, 6);
        }
      }
    }
  } catch (const std::exception &e) {
    PyErr_SetString(PyExc_RuntimeError, e.what());
    rc = -1;
  }
  for (Py_buffer *b : {&parent, &type, &axis, &place, &inertia, &fplace, &pg, &Rg})
    PyBuffer_Release(b);
  return rc;
}

// set_gains(b, k, D_bar / h^2, D_bar^-1 / kappa, D_bar, tau_max): the tunable parameters.
static PyObject *law_set_gains(LawObject *self, PyObject *const *a, Py_ssize_t n) {
  if (n != 6) {
    PyErr_SetString(PyExc_TypeError, "set_gains takes 6 arguments");
    return nullptr;
  }
  double b = PyFloat_AsDouble(a[0]), k = PyFloat_AsDouble(a[1]);
  if (PyErr_Occurred()) return nullptr;
  if (!read(a[2], self->Dh2, 6, "D_bar/h^2") || !read(a[3], self->Dik, 6, "D_bar^-1/kappa") ||
      !read(a[4], self->D, 6, "D_bar") || !read(a[5], self->tau_max, 6, "tau_max"))
    return nullptr;
  self->b = b;
  self->k = k;
  self->pending = false;
  Py_RETURN_NONE;
}

// --- the history of eq. 8 ---------------------------------------------------------------------------

// set_history(q1, q2, c, tau1): from the Python estimator (controllers/tde.py history()).
static PyObject *law_set_history(LawObject *self, PyObject *const *a, Py_ssize_t n) {
  if (n != 4) {
    PyErr_SetString(PyExc_TypeError, "set_history takes 4 arguments");
    return nullptr;
  }
  if (!read(a[0], self->q1, 6, "q1") || !read(a[1], self->q2, 6, "q2") ||
      !read(a[2], self->c, 6, "c") || !read(a[3], self->tau1, 6, "tau1"))
    return nullptr;
  self->pending = false;
  Py_RETURN_NONE;
}

// history() -> (q1, q2, c, tau1), lists of 6 floats.
static PyObject *law_history(LawObject *self, PyObject *) {
  return Py_BuildValue("(NNNN)", list_of(self->q1, 6), list_of(self->q2, 6), list_of(self->c, 6),
                       list_of(self->tau1, 6));
}

// commit(): the pending q_k and tau_k become the history (TimeDelayEstimator.update).
static PyObject *law_commit(LawObject *self, PyObject *) {
  if (!self->pending) {
    PyErr_SetString(PyExc_RuntimeError, "commit() needs a preceding law() at this sample");
    return nullptr;
  }
  for (int i = 0; i < 6; i++) {
    self->q2[i] = self->q1[i];
    self->q1[i] = self->pq[i];
    self->tau1[i] = self->ptau[i];
    self->c[i] = self->q2[i] - (self->q1[i] + self->q1[i]);   // q_{k-2} - 2 q_{k-1}
  }
  self->pending = false;
  Py_RETURN_NONE;
}

// --- kinematics -------------------------------------------------------------------------------------

// [p, quat (qw >= 0)] of a placement (controllers/impedance.py _pose: pin.SE3ToXYZQUAT's
// quaternion, Eigen's from the rotation matrix).
static void pose7(const pin::SE3 &M, double *out) {
  for (int i = 0; i < 3; i++) out[i] = M.translation()[i];
  Eigen::Map<Eigen::Quaterniond>(out + 3) = M.rotation();
  if (out[6] < 0.0)
    for (int i = 3; i < 7; i++) out[i] = -out[i];
}

// ee_pose(q) -> the tool pose (7 floats) with the nominal kinematics (share_ee_pose).
static PyObject *law_ee_pose(LawObject *self, PyObject *q) {
  double x[7];
  if (!read(q, x, 6, "q")) return nullptr;
  for (int i = 0; i < 6; i++) self->qv[i] = x[i];
  try {
    pin::forwardKinematics(*self->model, *self->data, self->qv);
    pose7(pin::updateFramePlacement(*self->model, *self->data, self->fid), x);
  } catch (const std::exception &e) {
    PyErr_SetString(PyExc_RuntimeError, e.what());
    return nullptr;
  }
  return list_of(x, 7);
}

// --- the law ----------------------------------------------------------------------------------------

// law(q, f, f_peer, x_peer, xi, desired_pose, ee_pos, R_d, twist_d, accel_d) -> (tau, diagnostics)
// (6 and 41 floats in the FMU's order: internal_wrench, internal_wrench_desired, xi_measured,
// desired_pose, position_error, orientation_error, H_hat, force_error), or None when J is near
// singular (the Python law then raises the error that says so). f_peer and x_peer are ignored in
// single mode (of x_peer the first 3 numbers are read). The trajectory's sample (desired_pose 7,
// ee_pos 3, R_d 9, twist_d 6, accel_d 6) comes from controllers/trajectory.py.
static PyObject *law_compute(LawObject *self, PyObject *const *a, Py_ssize_t n) {
  if (n != 10) {
    PyErr_SetString(PyExc_TypeError, "law takes 10 arguments");
    return nullptr;
  }
  double q[6], f[6], fp[6], xp[7], xi[6], obj[7], ee[3], Rd_[9], twist[6], acc[6];
  if (!read(a[0], q, 6, "q") || !read(a[1], f, 6, "wrench") || !read(a[4], xi, 6, "xi") ||
      !read(a[5], obj, 7, "desired pose") || !read(a[6], ee, 3, "ee position") ||
      !read(a[7], Rd_, 9, "R_d") || !read(a[8], twist, 6, "twist") ||
      !read(a[9], acc, 6, "accel"))
    return nullptr;
  if (self->dual) {
    if (!read(a[2], fp, 6, "peer wrench")) return nullptr;
    const Py_ssize_t nx = PySequence_Size(a[3]);
    if (nx < 3 || !read(a[3], xp, nx == 3 ? 3 : 7, "peer ee pose")) {
      if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "peer ee pose: 3 or 7 numbers");
      return nullptr;
    }
  }
  pin::Model &m = *self->model;
  pin::Data &d = *self->data;

  // eq. 8 (velocity_and_estimate's hot path): qd = (q - q1) (1/h), H_hat = tau1 - (D/h^2) (q + c)
  double qd[6], H[6];
  for (int i = 0; i < 6; i++) {
    qd[i] = (q[i] - self->q1[i]) * self->inv_h;
    H[i] = self->tau1[i] - self->Dh2[i] * (q[i] + self->c[i]);
    self->qv[i] = q[i];
    self->qdv[i] = qd[i];
  }
  // the kinematics (ArmController._kin)
  pin::forwardKinematics(m, d, self->qv, self->qdv, self->zero);
  const pin::Motion acc_f = pin::getFrameClassicalAcceleration(m, d, self->fid,
                                                               pin::LOCAL_WORLD_ALIGNED);
  pin::computeJointJacobians(m, d);
  const pin::SE3 &oMf = pin::updateFramePlacement(m, d, self->fid);
  self->J.setZero();
  pin::getFrameJacobian(m, d, self->fid, pin::LOCAL_WORLD_ALIGNED, self->J);
  const M6x &J = self->J;
  const Eigen::Vector3d &x = oMf.translation();
  const Eigen::Matrix3d &R = oMf.rotation();
  double Jdqd[6];
  for (int i = 0; i < 3; i++) {
    Jdqd[i] = acc_f.linear()[i];
    Jdqd[3 + i] = acc_f.angular()[i];
  }

  double fI[6], fId[6], xim[6], pos_err[3];
  const double x0 = x[0], x1 = x[1], x2 = x[2];
  if (self->dual) {
    // the object frame through the grasp: x + R p_g, R R_g
    const Eigen::Vector3d r = R * self->p_g;
    const double o0 = x0 + r[0], o1 = x1 + r[1], o2 = x2 + r[2];
    const Eigen::Matrix3d Ro = R * self->R_g;
    // arm_internal_floats (eqs. 14/33, 17, xi measured in object axes)
    const double c0 = o0 - x0, c1 = o1 - x1, c2 = o2 - x2;          // p: ee to object (eq. 16)
    const double e0 = o0 - xp[0], e1 = o1 - xp[1], e2 = o2 - xp[2];  // p_peer
    const double a0 = f[0], a1 = f[1], a2 = f[2], a3 = f[3], a4 = f[4], a5 = f[5];
    const double b0 = fp[0], b1 = fp[1], b2 = fp[2], b3 = fp[3], b4 = fp[4], b5 = fp[5];
    const double d0 = c0 - e0, d1 = c1 - e1, d2 = c2 - e2;
    fI[0] = (a0 - b0) * 0.5;
    fI[1] = (a1 - b1) * 0.5;
    fI[2] = (a2 - b2) * 0.5;
    fI[3] = (a3 - b3 - (d1 * b2 - d2 * b1)) * 0.5;
    fI[4] = (a4 - b4 - (d2 * b0 - d0 * b2)) * 0.5;
    fI[5] = (a5 - b5 - (d0 * b1 - d1 * b0)) * 0.5;
    const double r00 = Ro(0, 0), r01 = Ro(0, 1), r02 = Ro(0, 2), r10 = Ro(1, 0), r11 = Ro(1, 1),
                 r12 = Ro(1, 2), r20 = Ro(2, 0), r21 = Ro(2, 1), r22 = Ro(2, 2);
    const double y0 = r00 * xi[0] + r01 * xi[1] + r02 * xi[2];
    const double y1 = r10 * xi[0] + r11 * xi[1] + r12 * xi[2];
    const double y2 = r20 * xi[0] + r21 * xi[1] + r22 * xi[2];
    const double y3 = r00 * xi[3] + r01 * xi[4] + r02 * xi[5];
    const double y4 = r10 * xi[3] + r11 * xi[4] + r12 * xi[5];
    const double y5 = r20 * xi[3] + r21 * xi[4] + r22 * xi[5];
    fId[0] = y0;
    fId[1] = y1;
    fId[2] = y2;
    fId[3] = y3 + c1 * y2 - c2 * y1;
    fId[4] = y4 + c2 * y0 - c0 * y2;
    fId[5] = y5 + c0 * y1 - c1 * y0;
    double g0 = a0 - b0, g1 = a1 - b1, g2 = a2 - b2;
    double g3 = a3 - (c1 * a2 - c2 * a1) - b3 + (e1 * b2 - e2 * b1);
    double g4 = a4 - (c2 * a0 - c0 * a2) - b4 + (e2 * b0 - e0 * b2);
    double g5 = a5 - (c0 * a1 - c1 * a0) - b5 + (e0 * b1 - e1 * b0);
    double hh = 0.5;
    if (self->arm_index != 2) {
      hh = -0.5;
      for (int i = 0; i < 6; i++) fId[i] = -fId[i];
    }
    g0 = hh * g0, g1 = hh * g1, g2 = hh * g2, g3 = hh * g3, g4 = hh * g4, g5 = hh * g5;
    xim[0] = r00 * g0 + r10 * g1 + r20 * g2;
    xim[1] = r01 * g0 + r11 * g1 + r21 * g2;
    xim[2] = r02 * g0 + r12 * g1 + r22 * g2;
    xim[3] = r00 * g3 + r10 * g4 + r20 * g5;
    xim[4] = r01 * g3 + r11 * g4 + r21 * g5;
    xim[5] = r02 * g3 + r12 * g4 + r22 * g5;
    pos_err[0] = obj[0] - o0;
    pos_err[1] = obj[1] - o1;
    pos_err[2] = obj[2] - o2;
  } else {   // eq. 24: the total wrench
    for (int i = 0; i < 6; i++) {
      fI[i] = f[i];
      fId[i] = xi[i];
      xim[i] = f[i];
    }
    pos_err[0] = ee[0] - x0;
    pos_err[1] = ee[1] - x1;
    pos_err[2] = ee[2] - x2;
  }
  double df[6];
  for (int i = 0; i < 6; i++) df[i] = fI[i] - fId[i];                // eq. 13 / 24
  Eigen::Matrix3d Rd;
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) Rd(i, j) = Rd_[3 * i + j];
  const Eigen::Matrix3d Rerr = Rd * R.transpose();
  const Eigen::Vector3d rot = pin::log3(Rerr);                       // axis-angle of R_d R^T
  const double dx[6] = {ee[0] - x0, ee[1] - x1, ee[2] - x2, rot[0], rot[1], rot[2]};

  // eqs. 11, 13, 18 in the kappa form: w = J^-1 (xdd_d + b xd_d + k dx - Jdot qd),
  // u = w - b qd - (1/kappa) D_bar^-1 J^T df
  V6 rhs;
  const double b = self->b, k = self->k;
  for (int i = 0; i < 6; i++) rhs[i] = acc[i] + b * twist[i] + k * dx[i] - Jdqd[i];
  const M6 Jf = J;
  const Eigen::PartialPivLU<M6> lu(Jf);
  // _solve's test of a singular J: |det J| from the LU against the two bounds, then the ratio
  double det = 1.0;
  for (int i = 0; i < 6; i++) det *= lu.matrixLU()(i, i);
  det = std::fabs(det);
  bool ok = det >= self->det_pass;
  if (!ok) {
    double fro = 0.0;
    for (int j = 0; j < 6; j++)
      for (int i = 0; i < 6; i++) fro += Jf(i, j) * Jf(i, j);
    const double bound = fro / 6.0;
    ok = det >= self->tol * (bound * bound * bound);
    if (!ok) {
      double prod = 1.0;
      for (int j = 0; j < 6; j++) prod *= Jf.col(j).squaredNorm();
      const double ratio = det / std::sqrt(prod);
      ok = ratio >= self->tol;
    }
  }
  if (!ok || !std::isfinite(det)) Py_RETURN_NONE;   // the Python law raises the error
  const V6 w = lu.solve(rhs);
  double tau[6];
  for (int i = 0; i < 6; i++) {
    double JTdf = 0.0;                                               // J^T df
    for (int r = 0; r < 6; r++) JTdf += df[r] * Jf(r, i);
    const double u = w[i] - b * qd[i] - self->Dik[i] * JTdf;
    const double td = self->D[i] * u + H[i];                         // eq. 19 / 24
    self->tau_demand[i] = td;
    tau[i] = td < -self->tau_max[i] ? -self->tau_max[i] : (td > self->tau_max[i] ? self->tau_max[i] : td);
    self->pq[i] = q[i];
    self->ptau[i] = tau[i];
  }
  self->pending = true;
  pose7(oMf, self->ee_pose);

  double diag[41];
  double *o = diag;
  for (int i = 0; i < 6; i++) *o++ = fI[i];
  for (int i = 0; i < 6; i++) *o++ = fId[i];
  for (int i = 0; i < 6; i++) *o++ = xim[i];
  for (int i = 0; i < 7; i++) *o++ = obj[i];
  for (int i = 0; i < 3; i++) *o++ = pos_err[i];
  *o++ = std::sqrt(rot[0] * rot[0] + rot[1] * rot[1] + rot[2] * rot[2]);
  for (int i = 0; i < 6; i++) *o++ = H[i];
  for (int i = 0; i < 6; i++) *o++ = df[i];
  PyObject *t = list_of(tau, 6), *g = list_of(diag, 41);
  if (!t || !g) {
    Py_XDECREF(t);
    Py_XDECREF(g);
    return nullptr;
  }
  PyObject *res = PyTuple_New(2);
  if (!res) {
    Py_DECREF(t);
    Py_DECREF(g);
    return nullptr;
  }
  PyTuple_SET_ITEM(res, 0, t);
  PyTuple_SET_ITEM(res, 1, g);
  return res;
}

// No C++ exception crosses into the interpreter (Pinocchio checks sizes by throwing).
static PyObject *law_law(LawObject *self, PyObject *const *a, Py_ssize_t n) {
  try {
    return law_compute(self, a, n);
  } catch (const std::exception &e) {
    PyErr_SetString(PyExc_RuntimeError, e.what());
    return nullptr;
  }
}

// extras() -> (tau_demand, ee_pose) of the last law(): what evaluate() reports beside.
static PyObject *law_extras(LawObject *self, PyObject *) {
  return Py_BuildValue("(NN)", list_of(self->tau_demand, 6), list_of(self->ee_pose, 7));
}

static PyObject *law_pending(LawObject *self, PyObject *) {
  return PyBool_FromLong(self->pending);
}

static PyMethodDef law_methods[] = {
    {"law", (PyCFunction)(void (*)(void))law_law, METH_FASTCALL,
     "law(q, f, f_peer, x_peer, xi, desired_pose, ee_pos, R_d, twist_d, accel_d) -> "
     "(tau, diagnostics) or None (J near singular)"},
    {"ee_pose", (PyCFunction)law_ee_pose, METH_O, "ee_pose(q) -> the tool pose, 7 floats"},
    {"commit", (PyCFunction)law_commit, METH_NOARGS, "the pending sample becomes history"},
    {"history", (PyCFunction)law_history, METH_NOARGS, "(q1, q2, c, tau1) of eq. 8"},
    {"set_history", (PyCFunction)(void (*)(void))law_set_history, METH_FASTCALL,
     "set_history(q1, q2, c, tau1)"},
    {"set_gains", (PyCFunction)(void (*)(void))law_set_gains, METH_FASTCALL,
     "set_gains(b, k, D_bar/h^2, D_bar^-1/kappa, D_bar, tau_max)"},
    {"extras", (PyCFunction)law_extras, METH_NOARGS, "(tau_demand, ee_pose) of the last law()"},
    {"pending", (PyCFunction)law_pending, METH_NOARGS, "whether law() awaits commit()"},
    {nullptr, nullptr, 0, nullptr}};

static PyTypeObject LawType = {PyVarObject_HEAD_INIT(nullptr, 0)};

static PyObject *version(PyObject *, PyObject *) { return PyUnicode_FromString(PINOCCHIO_VERSION); }

static PyMethodDef module_methods[] = {
    {"pinocchio_version", version, METH_NOARGS, "the Pinocchio version of the headers"},
    {nullptr, nullptr, 0, nullptr}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_rifi_law",
                                    "The impedance law compiled (controllers/native).", -1,
                                    module_methods};

extern "C" __attribute__((visibility("default"))) PyObject *PyInit__rifi_law(void) {
  LawType.tp_name = "_rifi_law.Law";
  LawType.tp_basicsize = sizeof(LawObject);
  LawType.tp_flags = Py_TPFLAGS_DEFAULT;
  LawType.tp_doc = "One arm's impedance law (controllers/native/rifi_law.cpp).";
  LawType.tp_new = law_new;
  LawType.tp_init = (initproc)law_init;
  LawType.tp_dealloc = (destructor)law_dealloc;
  LawType.tp_methods = law_methods;
  if (PyType_Ready(&LawType) < 0) return nullptr;
  PyObject *m = PyModule_Create(&module);
  if (!m) return nullptr;
  Py_INCREF(&LawType);
  if (PyModule_AddObject(m, "Law", (PyObject *)&LawType) < 0) {
    Py_DECREF(&LawType);
    Py_DECREF(m);
    return nullptr;
  }
  return m;
}
