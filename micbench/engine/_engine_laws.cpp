// micbench's compiled engine, its second translation unit: the built-in controllers (controllers/base.py, mic.py,
// oic.py, ic.py, task.py), in the plane with its closed forms and in 3-D with the general ones (orientation.py), their
// estimators (estimators.py), and the 3-D record (sim/records.py SpatialRecord._log). See _engine.cpp.

#include "engine.hpp"

namespace micbench_engine {

// --- what the built-in laws share in both spaces (controllers/base.py) -----------------------------------------------

// Controller.solve_task: J_C^-1 rhs with the Hadamard-ratio singularity test (|det J| against the product of its row norms)
VectorXd task_solve(const std::string & name, double t, const MatrixXd & J, const VectorXd & rhs) {
  LUSolve s(J);
  double norms = J.rowwise().norm().prod();
  if (!(s.abs_det >= 1e-6 * norms))
    throw NumericalFailure(name + ": J_C is singular at t = " + fmt3(t) + " s (an arm is at a kinematic singularity)");
  return s.lu.solve(rhs);
}

// a redundant arm's posture in J_C's null space (Controller.null_torque): the law's constants, and tau_0 at (q, v)
struct NullSpace {
  bool redundant = false;
  VectorXd posture;
  double k = 0.0, d = 0.0;
  std::vector<int> joints;  // the arm joints in the robot's coordinates
  explicit NullSpace(const py::dict & spec);
  VectorXd torque(const MatrixXd & H, const VectorXd & q, const VectorXd & v) const;  // empty where not redundant
};

// task_space_command: the one task-space solve of every law. Square J: H J^-1 rhs + C + J^T F (today's law, operation for
// operation); wide J (a redundant arm): J^T Lambda (rhs + J H^-1 C) + J^T F + (I - J^T Jbar^T) tau_0, Lambda =
// (J H^-1 J^T)^-1, tau_0 the null-space torque (empty: none)
VectorXd task_space_command(const std::string & name, double t, const MatrixXd & H, const VectorXd & C, const MatrixXd & J,
                            const VectorXd & rhs, const VectorXd & wrench, const VectorXd & tau0) {
  const int m = static_cast<int>(J.rows()), n = static_cast<int>(J.cols());
  if (m == n) return H * task_solve(name, t, J, rhs) + C + J.transpose() * wrench;
  // the Hadamard ratio of J J^T's rows: det(J J^T) <= prod |row|^2, 0 at a kinematic singularity
  const MatrixXd gram = J * J.transpose();
  Eigen::PartialPivLU<MatrixXd> g(gram);
  const auto d = g.matrixLU().diagonal();
  double logdet = 0.0;
  bool positive = g.permutationP().determinant() > 0;
  for (Eigen::Index i = 0; i < d.size(); ++i) {
    if (d(i) < 0) positive = !positive;
    logdet += std::log(std::abs(d(i)));
  }
  const double bound = 2 * std::log(1e-6) + J.rowwise().squaredNorm().array().log().sum();
  if (!positive || !(logdet >= bound))
    throw NumericalFailure(name + ": J_C is singular at t = " + fmt3(t) + " s (an arm is at a kinematic singularity)");
  MatrixXd rhs_h(n, m + 2);
  rhs_h << J.transpose(), C, (tau0.size() ? tau0 : VectorXd::Zero(n));
  LUSolve h(H);
  h.require_regular();
  const MatrixXd X = h.lu.solve(rhs_h);  // H^-1 [J^T, C, tau_0]
  const MatrixXd inv_lambda = J * X.leftCols(m);
  MatrixXd rhs_l(m, 2);
  rhs_l << rhs + J * X.col(m), J * X.col(m + 1);
  LUSolve l(inv_lambda);
  l.require_regular();
  const MatrixXd y = l.lu.solve(rhs_l);
  VectorXd Q = J.transpose() * (y.col(0) - y.col(1) + wrench);
  if (tau0.size()) Q += tau0;
  return Q;
}

// Controller.null_torque: tau_0 = H_jj (K_n (q_posture - q) - D_n qdot) on the arm joints, zero on a base's coordinates
NullSpace::NullSpace(const py::dict & spec) {
  redundant = get<bool>(spec, "redundant");
  posture = get<VectorXd>(spec, "posture");
  k = get<double>(spec, "k");
  d = get<double>(spec, "d");
  joints = get<std::vector<int>>(spec, "joints");
}

VectorXd NullSpace::torque(const MatrixXd & H, const VectorXd & q, const VectorXd & v) const {
  if (!redundant) return VectorXd();
  const int nj = static_cast<int>(joints.size());
  VectorXd e(nj);
  for (int i = 0; i < nj; ++i) e(i) = k * (posture(i) - q(joints[i])) - d * v(joints[i]);
  VectorXd tau = VectorXd::Zero(H.rows());
  for (int i = 0; i < nj; ++i) {
    double sum = 0.0;
    for (int j = 0; j < nj; ++j) sum += H(joints[i], joints[j]) * e(j);
    tau(joints[i]) = sum;
  }
  return tau;
}

// free_floating_command: the generalised-Jacobian law on an unactuated base of ``nb`` coordinates (q's first); the joints'
// law is task_space_command on (H*, C*, J*), with the null-space torque's joint entries
VectorXd free_floating_command(const std::string & name, double t, const MatrixXd & H, const VectorXd & C, const MatrixXd & J,
                               const VectorXd & Jdv, const VectorXd & a_task, const VectorXd & wrench, int nb, const VectorXd & tau0) {
  const int n = static_cast<int>(H.rows()), nj = n - nb;
  MatrixXd rhs_b(nb, nj + 1 + J.rows());
  rhs_b << H.block(0, nb, nb, nj), C.head(nb), J.leftCols(nb).transpose();
  LUSolve hb(H.topLeftCorner(nb, nb));
  hb.require_regular();
  MatrixXd Hb_inv_Hbm = hb.lu.solve(rhs_b);
  MatrixXd Hbm_part = Hb_inv_Hbm.leftCols(nj);
  VectorXd Cb_part = Hb_inv_Hbm.col(nj);
  MatrixXd Jb_part = Hb_inv_Hbm.rightCols(J.rows());
  MatrixXd H_star = H.bottomRightCorner(nj, nj) - H.block(nb, 0, nj, nb) * Hbm_part;
  VectorXd C_star = C.tail(nj) - H.block(nb, 0, nj, nb) * Cb_part;
  MatrixXd J_b = J.leftCols(nb);
  MatrixXd J_star = J.rightCols(nj) - J_b * Hbm_part;
  VectorXd base_bias = J_b * (Cb_part + Jb_part * wrench);
  return task_space_command(name, t, H_star, C_star, J_star, a_task - Jdv + base_bias, wrench,
                            tau0.size() ? VectorXd(tau0.tail(nj)) : VectorXd());
}

// the grasps' F_e stacked in arm order (Measurement.grasp_forces concatenated)
VectorXd stacked(const std::vector<VectorXd> & grasp_forces) {
  int k_total = 0;
  for (const auto & f : grasp_forces) k_total += static_cast<int>(f.size());
  VectorXd Fe(k_total);
  int off = 0;
  for (const auto & f : grasp_forces) { Fe.segment(off, f.size()) = f; off += static_cast<int>(f.size()); }
  return Fe;
}

// --- estimators (controllers/estimators.py) --------------------------------------------------

struct Estimator {
  int type;  // 0 finite difference, 1 low-pass, 2 exact
  bool second_difference;
  int m, history;
  double dt, alpha;
  int ring_size() const { return type == 2 ? 0 : 3 * history; }

  // Fc_hat and the new state (ring newest first, then the filter's output for the low-pass)
  Vec3 estimate(VectorXd & state, const Vec3 & x, const Vec3 & xd, const Eigen::Matrix3d & M, const Vec3 & F_omega,
                const Vec3 & F_o, const Vec3 & G_Fe, const Vec3 & true_force) const {
    if (type == 2) return true_force;
    const int n = ring_size();
    Vec3 xdd;
    if (second_difference)
      xdd = (x - 2.0 * state.segment<3>(3 * (m - 1)) + state.segment<3>(3 * (2 * m - 1))) / (dt * dt);
    else
      xdd = (xd - state.segment<3>(3 * (m - 1))) / dt;
    Vec3 raw = M * xdd + F_omega - F_o - G_Fe;
    VectorXd ring(n);
    ring.head<3>() = second_difference ? x : xd;
    ring.tail(n - 3) = state.head(n - 3);
    state.head(n) = ring;
    if (type == 0) return raw;
    Vec3 y_prev = state.segment<3>(n);
    Vec3 y = y_prev + alpha * (raw - y_prev);
    state.segment<3>(n) = y;
    return y;
  }
};

// --- the built-in controllers (controllers/base.py, mic.py, oic.py, ic.py) -------------------

struct Controller {
  std::string name;
  int kind;  // 0 mic, 1 oic, 2 ic
  RobotModel robot;
  NullSpace null;
  Estimator est;
  bool floating, base_actuated;
  int n_base_rows, n_base;  // rows of x~ for the base; the base's coordinates in the robot's q
  std::vector<int> ee_index, ufc_index, angle_rows, grasp_kind;  // grasp_kind: 1 rigid, 0 force only
  Vec3 M_d, K_d, K_p, F_o;
  VectorXd md_t, kd_t, kp_t, W, F_int;
  bool has_F_int;
  Eigen::Matrix3d M_obj;
  MatrixXd grasp_points;  // (n_arms, 2)
  Vec3 base_hold;

  Controller(const py::dict & spec)
      : name(get<std::string>(spec, "name")), robot(spec["robot"].cast<py::dict>()), null(spec["null_space"].cast<py::dict>()) {
    std::string k = get<std::string>(spec, "kind");
    kind = k == "mic" ? 0 : k == "oic" ? 1 : k == "ic" ? 2 : -1;
    if (kind < 0) throw std::invalid_argument("micbench engine: unsupported controller " + k);
    auto e = spec["estimator"].cast<py::dict>();
    std::string et = get<std::string>(e, "type");
    est.type = et == "finite_difference" ? 0 : et == "low_pass" ? 1 : et == "exact" ? 2 : -1;
    if (est.type < 0) throw std::invalid_argument("micbench engine: unsupported estimator " + et);
    est.second_difference = get<std::string>(e, "formula") == "second_difference";
    est.m = get<int>(e, "m");
    est.history = est.second_difference ? 2 * est.m : est.m;
    est.dt = get<double>(e, "dt");
    est.alpha = get<double>(e, "alpha");
    floating = get<bool>(spec, "floating");
    base_actuated = get<bool>(spec, "base_actuated");
    n_base_rows = get<int>(spec, "n_base_rows");
    n_base = get<int>(spec, "n_base");
    ee_index = get<std::vector<int>>(spec, "ee_index");
    ufc_index = get<std::vector<int>>(spec, "ufc_index");
    angle_rows = get<std::vector<int>>(spec, "angle_rows");
    grasp_kind = get<std::vector<int>>(spec, "grasp_rigid");
    M_d = get<Vec3>(spec, "M_d");
    K_d = get<Vec3>(spec, "K_d");
    K_p = get<Vec3>(spec, "K_p");
    F_o = get<Vec3>(spec, "F_o");
    md_t = get<VectorXd>(spec, "md_t");
    kd_t = get<VectorXd>(spec, "kd_t");
    kp_t = get<VectorXd>(spec, "kp_t");
    W = get<VectorXd>(spec, "W");
    F_int = get<VectorXd>(spec, "F_int");
    has_F_int = get<bool>(spec, "has_F_int");
    M_obj = get<Eigen::Matrix3d>(spec, "M_object");
    grasp_points = get<MatrixXd>(spec, "grasp_points");
    base_hold = get<Vec3>(spec, "base_hold");
  }

  // Eq. 7's grasp matrix G(theta), shape (3, sum k_i)
  MatrixXd grasp_matrix(double theta) const {
    const double c = std::cos(theta), s = std::sin(theta);
    int k = 0;
    for (int r : grasp_kind) k += r ? 3 : 2;
    MatrixXd G = MatrixXd::Zero(3, k);
    int col = 0;
    for (int a = 0; a < grasp_points.rows(); ++a) {
      double x0 = grasp_points(a, 0), y0 = grasp_points(a, 1);
      double rx = c * x0 - s * y0, ry = s * x0 + c * y0;
      G(0, col) = 1.0; G(1, col + 1) = 1.0;
      G(2, col) = -ry; G(2, col + 1) = rx;
      if (grasp_kind[a]) { G(2, col + 2) = 1.0; col += 3; } else { col += 2; }
    }
    return G;
  }

  // J_C^-1 rhs with the Hadamard-ratio singularity test of Controller.solve_task
  VectorXd solve_task(double t, const MatrixXd & J, const VectorXd & rhs) const { return task_solve(name, t, J, rhs); }

  VectorXd command(double t, const MatrixXd & H, const VectorXd & C, const MatrixXd & J, const VectorXd & Jdv,
                   const VectorXd & a_task, const VectorXd & wrench, const VectorXd & q, const VectorXd & v) const {
    const VectorXd tau0 = null.torque(H, q, v);
    if (!floating) {
      VectorXd Q = task_space_command(name, t, H, C, J, a_task - Jdv, wrench, tau0);
      if (base_actuated || n_base == 0) return Q;
      return Q.tail(Q.size() - n_base);
    }
    return free_floating_command(name, t, H, C, J, Jdv, a_task, wrench, 3, tau0);  // (the base's 3 coordinates first)
  }

  // one sample: the command (before limits) and the contact-force estimate; ``state`` in place
  VectorXd step(double t, const VectorXd & q, const VectorXd & v, const Vec3 & x, const Vec3 & xd,
                const std::vector<VectorXd> & grasp_forces, const Vec3 & true_force, VectorXd & state,
                const Vec3 & x_des, const Vec3 & xd_des, const Vec3 & xdd_des, const VectorXd & xt_des, const VectorXd & vt_des,
                const VectorXd & at_des, Vec3 & Fc_hat) {
    const VectorXd Fe = stacked(grasp_forces);

    Vec3 a_cmd = Vec3::Zero();
    VectorXd F_e_req;
    if (kind != 2) {  // object level, Eq. 11-15
      Vec3 e = x_des - x, ed = xd_des - xd;
      MatrixXd G = grasp_matrix(x(2));
      Vec3 G_Fe = G * Fe;
      Fc_hat = est.estimate(state, x, xd, M_obj, Vec3::Zero(), F_o, G_Fe, true_force);
      a_cmd = xdd_des + (K_d.cwiseProduct(ed) + K_p.cwiseProduct(e) + Fc_hat).cwiseQuotient(M_d);
      MatrixXd GW = G * W.cwiseInverse().asDiagonal();
      MatrixXd A = GW * G.transpose();
      LUSolve s(A);
      s.require_regular();  // weighted_pseudoinverse's solve
      MatrixXd G_pinv = s.lu.solve(GW).transpose();
      F_e_req = G_pinv * (M_obj * a_cmd - (Fc_hat + F_o));
      if (has_F_int) F_e_req = F_e_req + F_int - G_pinv * (G * F_int);
    } else {
      Fc_hat.setConstant(std::numeric_limits<double>::quiet_NaN());
    }

    robot.update(q, v);
    MatrixXd poses, J_all, H = robot.H();
    VectorXd bias_all;
    robot.ee_terms(poses, J_all, bias_all);
    const int n_ee = static_cast<int>(ee_index.size());
    const int n_rows = n_base_rows + n_ee;
    VectorXd x_t(n_rows), Jdv(n_rows);
    MatrixXd J = MatrixXd::Zero(n_rows, robot.n);
    for (int b = 0; b < n_base_rows; ++b) { x_t(b) = q(b); J(b, b) = 1.0; Jdv(b) = 0.0; }
    for (int i = 0; i < n_ee; ++i) {
      int idx = ee_index[i];
      x_t(n_base_rows + i) = poses(idx / 3, idx % 3);
      J.row(n_base_rows + i) = J_all.row(idx);
      Jdv(n_base_rows + i) = bias_all(idx);
    }
    VectorXd a_t(n_rows), wrench = VectorXd::Zero(n_rows);
    if (kind == 0 || kind == 2) {
      VectorXd e_t = xt_des - x_t;
      for (int r : angle_rows) e_t(r) = wrap_angle(e_t(r));
      VectorXd ed_t = vt_des - J * v;
      VectorXd force(n_rows);
      if (kind == 0) {
        for (int r = 0; r < n_rows; ++r) force(r) = Fc_hat(ufc_index[r]);
        wrench.tail(n_ee) = F_e_req;
      } else {  // IC: each end-effector's own interaction force, F_ext = -F_e
        force.setZero();
        force.tail(n_ee) = -Fe;
        wrench = -force;
      }
      a_t = at_des + (kd_t.cwiseProduct(ed_t) + kp_t.cwiseProduct(e_t) + force).cwiseQuotient(md_t);
    } else {  // OIC: the end-effector accelerations the commanded object motion implies
      const double c = std::cos(x(2)), s = std::sin(x(2)), omega = xd(2), alpha = a_cmd(2);
      for (int i = 0; i < n_ee; ++i) {
        int idx = ee_index[i], a = idx / 3, comp = idx % 3;
        double x0 = grasp_points(a, 0), y0 = grasp_points(a, 1);
        double rx = x0 * c + y0 * (-s), ry = x0 * s + y0 * c;  // rows R(theta) r^0 (as r0 @ [[c, s], [-s, c]])
        double rpx = -ry, rpy = rx;                              // z x r
        double a_pt = comp == 0 ? alpha * rpx - (omega * omega) * rx : alpha * rpy - (omega * omega) * ry;
        a_t(n_base_rows + i) = comp == 2 ? a_cmd(2) : a_cmd(comp) + a_pt;
      }
      for (int b = 0; b < n_base_rows; ++b) {
        double base_e = base_hold(b) - x_t(b);
        if (std::find(angle_rows.begin(), angle_rows.end(), b) != angle_rows.end()) base_e = wrap_angle(base_e);  // as task_error
        double base_ed = -(J.row(b) * v)(0);
        a_t(b) = (K_d(b) * base_ed + K_p(b) * base_e) / M_d(b);
      }
      wrench.tail(n_ee) = F_e_req;
    }
    return command(t, H, robot.data.nle, J, Jdv, a_t, wrench, q, v);
  }
};

// --- the built-in controllers in 3-D (controllers/base.py's general forms, orientation.py, estimators.py) ----------


// rotations.py: R(delta) = Rz Ry Rx, S(delta) of Eq. 10 (omega = S delta'), its rate, and S^-1 omega in closed form
Mat3 rpy_matrix(const Vec3 & rpy) {
  const double cr = std::cos(rpy(0)), sr = std::sin(rpy(0)), cp = std::cos(rpy(1)), sp = std::sin(rpy(1)),
               cy = std::cos(rpy(2)), sy = std::sin(rpy(2));
  Mat3 R;
  R << cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
       sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
       -sp, cp * sr, cp * cr;
  return R;
}

Mat3 euler_rate_matrix(const Vec3 & rpy) {
  const double cp = std::cos(rpy(1)), sp = std::sin(rpy(1)), cy = std::cos(rpy(2)), sy = std::sin(rpy(2));
  Mat3 S;
  S << cy * cp, -sy, 0.0, sy * cp, cy, 0.0, -sp, 0.0, 1.0;
  return S;
}

Vec3 euler_rates(const Vec3 & rpy, const Vec3 & omega) {
  const double cy = std::cos(rpy(2)), sy = std::sin(rpy(2));
  const double roll_rate = (cy * omega(0) + sy * omega(1)) / std::cos(rpy(1));
  return Vec3(roll_rate, -sy * omega(0) + cy * omega(1), omega(2) + std::sin(rpy(1)) * roll_rate);
}

Mat3 euler_rate_matrix_dot(const Vec3 & rpy, const Vec3 & rates) {
  const double cp = std::cos(rpy(1)), sp = std::sin(rpy(1)), cy = std::cos(rpy(2)), sy = std::sin(rpy(2));
  const double dp = rates(1), dy = rates(2);
  Mat3 D;
  D << -sy * cp * dy - cy * sp * dp, -cy * dy, 0.0, cy * cp * dy - sy * sp * dp, -sy * dy, 0.0, -cp * dp, 0.0, 0.0;
  return D;
}

Mat3 skew(const Vec3 & r) {
  Mat3 S;
  S << 0.0, -r(2), r(1), r(2), 0.0, -r(0), -r(1), r(0), 0.0;
  return S;
}

Vec3 wrap_angles(const Vec3 & a) { return Vec3(wrap_angle(a(0)), wrap_angle(a(1)), wrap_angle(a(2))); }


Motion object_motion(const Vec6 & x, const Vec6 & xd, const Vec6 & xdd) {
  const Vec3 delta = x.tail<3>(), rate = xd.tail<3>();
  const Mat3 S = euler_rate_matrix(delta);
  return {x.head<3>(), rpy_matrix(delta), xd.head<3>(), S * rate, xdd.head<3>(),
          S * xdd.tail<3>() + euler_rate_matrix_dot(delta, rate) * rate};
}

// task.py's point_motion: a point fixed in the body at r0
Motion point_motion(const Motion & m, const Vec3 & r0) {
  const Vec3 r = m.R * r0;
  const Vec3 wr = m.w.cross(r);
  return {m.p + r, m.R, m.v + wr, m.w, m.a + m.al.cross(r) + m.w.cross(wr), m.al};
}

// orientation.py: Euler angles (the paper's, Eq. 10) or the rotation vector
struct Orientation {
  bool euler;
  Vec3 coordinates(const Mat3 & R) const { return euler ? Vec3(pinocchio::rpy::matrixToRpy(R)) : Vec3(pinocchio::log3(R)); }
  Mat3 matrix(const Vec3 & c) const { return euler ? rpy_matrix(c) : Mat3(pinocchio::exp3(c)); }
  Vec3 error(const Vec3 & c_des, const Vec3 & c) const {
    if (euler) return wrap_angles(c_des - c);
    return pinocchio::log3(Mat3(matrix(c_des) * matrix(c).transpose()));
  }
  void check(const Vec3 & c, const std::string & body, const std::string & who, double t) const {
    if (euler && std::abs(std::cos(c(1))) < 0.01) {  // EULER_SINGULARITY_MARGIN
      char buf[64];
      std::snprintf(buf, sizeof buf, "%.2f", c(1) * (180.0 / M_PI));
      throw NumericalFailure(who + ": S(delta) of " + body + " is singular at t = " + fmt3(t) + " s (pitch " + buf +
                             " deg; Euler angles, Eq. 10); use impedance.orientation: rotation_vector");
    }
  }
  // alpha = S delta'' + S' delta' ; its inverse
  Vec3 angular_acceleration(const Vec3 & c, const Vec3 & rate, const Vec3 & acc) const {
    return euler_rate_matrix(c) * acc + euler_rate_matrix_dot(c, rate) * rate;
  }
  Vec3 coordinate_acceleration(const Vec3 & c, const Vec3 & rate, const Vec3 & alpha) const {
    return euler_rates(c, alpha - euler_rate_matrix_dot(c, rate) * rate);
  }
};

// estimators.py in 3-D: finite differences of (x, Euler angles) or, with the rotation vector, of (x_G, R) and (v, omega)
struct Estimator3 {
  int type;  // 0 finite difference, 1 low-pass, 2 exact
  bool second_difference, rotation;
  int m, history, dim;  // dim: one ring sample's size (6; 12 for (x_G, R) samples)
  double dt, alpha;
  int ring_size() const { return type == 2 ? 0 : dim * history; }

  VectorXd estimate(VectorXd & state, const VectorXd & x, const VectorXd & xd, const MatrixXd & M, const Vec6 & F_omega,
                    const Vec6 & F_o, const Vec6 & G_Fe, const Vec6 & true_force) const {
    if (type == 2) return true_force;
    const int n = ring_size();
    Vec6 xdd;
    if (second_difference && rotation) {  // RotationFiniteDifferenceEstimator: mean angular velocities on SO(3)
      const VectorXd s1 = state.segment(dim * (m - 1), dim), s2 = state.segment(dim * (2 * m - 1), dim);
      auto rot = [](const VectorXd & sample) { return Mat3(Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(sample.data() + 3)); };
      const Mat3 R0 = rot(x), R1 = rot(s1), R2 = rot(s2);
      const Vec3 w_new = R1 * pinocchio::log3(Mat3(R1.transpose() * R0)) / dt;
      const Vec3 w_old = R2 * pinocchio::log3(Mat3(R2.transpose() * R1)) / dt;
      xdd << (x.head<3>() - 2.0 * s1.head<3>() + s2.head<3>()) / (dt * dt), (w_new - w_old) / dt;
    } else if (second_difference) {
      xdd = (x - 2.0 * state.segment(dim * (m - 1), dim) + state.segment(dim * (2 * m - 1), dim)) / (dt * dt);
    } else {
      xdd = (xd - state.segment(dim * (m - 1), dim)) / dt;
    }
    Vec6 raw = M * xdd + F_omega - F_o - G_Fe;
    VectorXd ring(n);
    ring.head(dim) = second_difference ? x : xd;
    ring.tail(n - dim) = state.head(n - dim);
    state.head(n) = ring;
    if (type == 0) return raw;
    const Vec6 y_prev = state.segment<6>(n);
    const Vec6 y = y_prev + alpha * (raw - y_prev);
    state.segment<6>(n) = y;
    return y;
  }
};

struct Controller3 {
  std::string name;
  int kind;  // 0 mic, 1 oic, 2 ic
  RobotModel robot;
  NullSpace null;
  Estimator3 est;
  Orientation orientation;
  bool floating, base_actuated;
  int n_base_rows, n_base, base_frame;
  std::vector<int> ee_index, ufc_index, angle_rows, grasp_rigid, wrench_rows;
  VectorXd ufc_mask;  // empty: every row takes its component
  struct Body { std::string name; int rows0, rows1, rot0, rot1; };
  std::vector<Body> bodies;
  Vec6 M_d, K_d, K_p, F_o;
  VectorXd md_t, kd_t, kp_t, W, F_int;
  bool has_F_int;
  double mass;
  Mat3 inertia;  // principal moments, body frame
  MatrixXd grasp_points;  // (n_arms, 3)
  std::vector<Mat3> R_rel;  // each end-effector's orientation relative to the object at t = 0
  VectorXd base_hold;       // x~ coordinates of the base pose to hold

  explicit Controller3(const py::dict & spec)
      : name(get<std::string>(spec, "name")), robot(spec["robot"].cast<py::dict>()), null(spec["null_space"].cast<py::dict>()) {
    std::string k = get<std::string>(spec, "kind");
    kind = k == "mic" ? 0 : k == "oic" ? 1 : k == "ic" ? 2 : -1;
    if (kind < 0) throw std::invalid_argument("micbench engine: unsupported controller " + k);
    auto e = spec["estimator"].cast<py::dict>();
    std::string et = get<std::string>(e, "type");
    est.type = et == "finite_difference" ? 0 : et == "low_pass" ? 1 : et == "exact" ? 2 : -1;
    if (est.type < 0) throw std::invalid_argument("micbench engine: unsupported estimator " + et);
    est.second_difference = get<std::string>(e, "formula") == "second_difference";
    est.rotation = get<bool>(e, "rotation");
    est.m = get<int>(e, "m");
    est.history = est.second_difference ? 2 * est.m : est.m;
    est.dim = get<int>(e, "dim");
    est.dt = get<double>(e, "dt");
    est.alpha = get<double>(e, "alpha");
    orientation.euler = get<std::string>(spec, "orientation") == "euler";
    floating = get<bool>(spec, "floating");
    base_actuated = get<bool>(spec, "base_actuated");
    n_base_rows = get<int>(spec, "n_base_rows");
    n_base = get<int>(spec, "n_base");
    base_frame = get<int>(spec, "base_frame");
    ee_index = get<std::vector<int>>(spec, "ee_index");
    ufc_index = get<std::vector<int>>(spec, "ufc_index");
    angle_rows = get<std::vector<int>>(spec, "angle_rows");
    grasp_rigid = get<std::vector<int>>(spec, "grasp_rigid");
    wrench_rows = get<std::vector<int>>(spec, "wrench_rows");
    ufc_mask = get<VectorXd>(spec, "ufc_mask");
    for (auto item : spec["bodies"].cast<py::list>()) {
      auto b = item.cast<py::tuple>();
      bodies.push_back({b[0].cast<std::string>(), b[1].cast<int>(), b[2].cast<int>(), b[3].cast<int>(), b[4].cast<int>()});
    }
    M_d = get<Vec6>(spec, "M_d");
    K_d = get<Vec6>(spec, "K_d");
    K_p = get<Vec6>(spec, "K_p");
    F_o = get<Vec6>(spec, "F_o");
    md_t = get<VectorXd>(spec, "md_t");
    kd_t = get<VectorXd>(spec, "kd_t");
    kp_t = get<VectorXd>(spec, "kp_t");
    W = get<VectorXd>(spec, "W");
    F_int = get<VectorXd>(spec, "F_int");
    has_F_int = get<bool>(spec, "has_F_int");
    mass = get<double>(spec, "mass");
    inertia = get<Mat3>(spec, "inertia");
    grasp_points = get<MatrixXd>(spec, "grasp_points");
    for (auto item : spec["R_rel"].cast<py::list>()) R_rel.push_back(item.cast<Mat3>());
    base_hold = get<VectorXd>(spec, "base_hold");
  }

  // general_grasp_matrix (Eq. 7): the blocks [[1, 0], [skew(r_i), 1]], a weld's six columns, a pivot's three
  MatrixXd grasp_matrix(const Mat3 & R) const {
    int k = 0;
    for (int r : grasp_rigid) k += r ? 6 : 3;
    MatrixXd G = MatrixXd::Zero(6, k);
    int col = 0;
    for (int a = 0; a < grasp_points.rows(); ++a) {
      const Vec3 r = R * Vec3(grasp_points.row(a).transpose());
      G.block<3, 3>(0, col).setIdentity();
      G.block<3, 3>(3, col) = skew(r);
      if (grasp_rigid[a]) {
        G.block<3, 3>(3, col + 3).setIdentity();
        col += 6;
      } else {
        col += 3;
      }
    }
    return G;
  }

  VectorXd solve_task(double t, const MatrixXd & J, const VectorXd & rhs) const { return task_solve(name, t, J, rhs); }

  // Controller.task_error
  VectorXd task_error(const VectorXd & x_des, const VectorXd & x) const {
    VectorXd e = x_des - x;
    if (angle_rows.empty()) return e;
    if (orientation.euler) {
      for (int r : angle_rows) e(r) = wrap_angle(e(r));
    } else {
      for (const Body & b : bodies)
        if (b.rot1 > b.rot0) e.segment<3>(b.rot0) = orientation.error(x_des.segment<3>(b.rot0), x.segment<3>(b.rot0));
    }
    return e;
  }

  // Controller.task_impedance; ``n_bodies``: the first bodies whose Euler rows are converted (-1: all)
  VectorXd task_impedance(double t, const VectorXd & x_des, const VectorXd & v_des, const VectorXd & a_des, const VectorXd & x,
                          const VectorXd & v, const VectorXd & F, int n_bodies = -1) const {
    const VectorXd e = task_error(x_des, x);
    VectorXd a = a_des + (kd_t.cwiseProduct(v_des - v) + kp_t.cwiseProduct(e) + F).cwiseQuotient(md_t);
    if (!orientation.euler) return a;
    const int nb = n_bodies < 0 ? static_cast<int>(bodies.size()) : n_bodies;
    for (int i = 0; i < nb; ++i) {
      const Body & b = bodies[i];
      if (b.rot1 <= b.rot0) continue;
      const int r = b.rot0;
      const Vec3 delta = x.segment<3>(r), delta_d = x_des.segment<3>(r);
      orientation.check(delta, b.name, name, t);
      orientation.check(delta_d, b.name + "'s desired orientation", name, t);
      const Vec3 rate = euler_rates(delta, v.segment<3>(r)), rate_d = euler_rates(delta_d, v_des.segment<3>(r));
      const Vec3 acc_d = orientation.coordinate_acceleration(delta_d, rate_d, a_des.segment<3>(r));
      const Vec3 acc = acc_d + (kd_t.segment<3>(r).cwiseProduct(rate_d - rate) + kp_t.segment<3>(r).cwiseProduct(e.segment<3>(r))
                                + F.segment<3>(r)).cwiseQuotient(md_t.segment<3>(r));
      a.segment<3>(r) = orientation.angular_acceleration(delta, rate, acc);
    }
    return a;
  }

  // Controller.task_generalised: (f, S^T n) per body with Euler angles
  VectorXd task_generalised(const VectorXd & F_t, const VectorXd & x_t) const {
    if (!orientation.euler) return F_t;
    VectorXd F = F_t;
    for (const Body & b : bodies)
      if (b.rot1 > b.rot0) F.segment<3>(b.rot0) = euler_rate_matrix(x_t.segment<3>(b.rot0)).transpose() * F_t.segment<3>(b.rot0);
    return F;
  }

  VectorXd task_wrench(const VectorXd & stacked) const {
    const int n_rows = static_cast<int>(ufc_index.size());
    VectorXd out = VectorXd::Zero(n_rows);
    if (wrench_rows.empty()) out.tail(n_rows - n_base_rows) = stacked;
    else for (std::size_t j = 0; j < wrench_rows.size(); ++j) out(n_base_rows + wrench_rows[j]) = stacked(j);
    return out;
  }

  VectorXd task_contact(const Vec6 & F) const {
    VectorXd out(ufc_index.size());
    for (std::size_t r = 0; r < ufc_index.size(); ++r) out(r) = F(ufc_index[r]);
    if (ufc_mask.size()) out = out.cwiseProduct(ufc_mask);
    return out;
  }

  // the frame's placement in x~'s coordinates, Jacobian (6, n) and Jdot qdot
  void frame_terms(int fid, Vec6 & x, MatrixXd & J, Vec6 & bias) {
    const auto & M = robot.data.oMf[fid];
    J.setZero(6, robot.n);
    pinocchio::getFrameJacobian(robot.model, robot.data, fid, LWA, J);
    bias = pinocchio::getFrameClassicalAcceleration(robot.model, robot.data, fid, LWA).toVector();
    x << M.translation(), orientation.coordinates(M.rotation());
  }

  // Controller.task_jacobian in 3-D (after robot.update)
  void task_jacobian(VectorXd & x_t, MatrixXd & J, VectorXd & Jdv) {
    const int na = static_cast<int>(robot.ee_frames.size());
    const int n_ee = static_cast<int>(ee_index.size()), n_rows = n_base_rows + n_ee;
    x_t.resize(n_rows);
    J.resize(n_rows, robot.n);
    Jdv.resize(n_rows);
    MatrixXd J_all(6 * na, robot.n), Ja(6, robot.n);
    VectorXd poses(6 * na), bias(6 * na);
    for (int a = 0; a < na; ++a) {
      const auto & M = robot.data.oMf[robot.ee_frames[a]];
      Ja.setZero();
      pinocchio::getFrameJacobian(robot.model, robot.data, robot.ee_frames[a], LWA, Ja);
      J_all.middleRows(6 * a, 6) = Ja;
      bias.segment<6>(6 * a) = pinocchio::getFrameClassicalAcceleration(robot.model, robot.data, robot.ee_frames[a], LWA).toVector();
      poses.segment<3>(6 * a) = M.translation();
      poses.segment<3>(6 * a + 3) = orientation.coordinates(Mat3(M.rotation() * R_rel[a].transpose()));
    }
    for (int i = 0; i < n_ee; ++i) {
      x_t(n_base_rows + i) = poses(ee_index[i]);
      J.row(n_base_rows + i) = J_all.row(ee_index[i]);
      Jdv(n_base_rows + i) = bias(ee_index[i]);
    }
    if (n_base_rows) {
      Vec6 xb, bb;
      MatrixXd Jb;
      frame_terms(base_frame, xb, Jb, bb);
      x_t.head(6) = xb;
      J.topRows(6) = Jb;
      Jdv.head(6) = bb;
    }
  }

  // Controller.task_desired from the object's desired motion (desired_ee: the rigid-grasp kinematics)
  void task_desired(const Vec6 & x_des, const Vec6 & xd_des, const Vec6 & xdd_des, VectorXd & p, VectorXd & v, VectorXd & a) const {
    const Motion motion = object_motion(x_des, xd_des, xdd_des);
    const Vec3 rot = orientation.coordinates(motion.R);
    const int na = static_cast<int>(grasp_points.rows());
    VectorXd P(6 * na), V(6 * na), A(6 * na);
    for (int i = 0; i < na; ++i) {
      const Motion pm = point_motion(motion, grasp_points.row(i).transpose());
      P.segment<6>(6 * i) << pm.p, rot;
      V.segment<6>(6 * i) << pm.v, pm.w;
      A.segment<6>(6 * i) << pm.a, pm.al;
    }
    const int n_ee = static_cast<int>(ee_index.size()), n_rows = n_base_rows + n_ee;
    p.resize(n_rows);
    v.setZero(n_rows);
    a.setZero(n_rows);
    if (n_base_rows) p.head(n_base_rows) = base_hold;
    for (int i = 0; i < n_ee; ++i) {
      p(n_base_rows + i) = P(ee_index[i]);
      v(n_base_rows + i) = V(ee_index[i]);
      a(n_base_rows + i) = A(ee_index[i]);
    }
  }

  VectorXd command(double t, const MatrixXd & H, const VectorXd & C, const MatrixXd & J, const VectorXd & Jdv,
                   const VectorXd & a_task, const VectorXd & wrench, const VectorXd & q, const VectorXd & v) {
    const VectorXd tau0 = null.torque(H, q, v);
    if (!floating) {
      VectorXd Q = task_space_command(name, t, H, C, J, a_task - Jdv, wrench, tau0);
      if (n_base == 0) return Q;
      if (!base_actuated) return Q.tail(Q.size() - n_base);
      // Controller.actuated: an actuated base's wrench from J_bb^T (f, n) = Q_b
      MatrixXd Jb(6, robot.n);
      Jb.setZero();
      pinocchio::getFrameJacobian(robot.model, robot.data, base_frame, LWA, Jb);
      const MatrixXd Jbb = Jb.leftCols(n_base);
      VectorXd out(Q.size());
      out.head(n_base) = Jbb.transpose().partialPivLu().solve(Q.head(n_base));
      out.tail(Q.size() - n_base) = Q.tail(Q.size() - n_base);
      return out;
    }
    return free_floating_command(name, t, H, C, J, Jdv, a_task, wrench, n_base, tau0);  // (the base's n_base coordinates first)
  }

  // one sample: the command (before limits) and the contact-force estimate; ``state`` in place
  VectorXd step(double t, const VectorXd & q, const VectorXd & v, const VectorXd & x, const VectorXd & xd,
                const std::vector<VectorXd> & grasp_forces, const VectorXd & true_force, VectorXd & state,
                const Vec6 & x_des, const Vec6 & xd_des, const Vec6 & xdd_des, VectorXd & Fc_hat) {
    const VectorXd Fe = stacked(grasp_forces);
    const Vec3 delta = x.tail<3>(), delta_rate = xd.tail<3>();
    const Mat3 R = rpy_matrix(delta);
    const Vec3 omega = euler_rate_matrix(delta) * delta_rate;

    Vec6 acc = Vec6::Zero(), Fc_gen = Vec6::Zero();
    VectorXd F_e_req;
    if (kind != 2) {  // ObjectLevelController.object_level, Eq. 9-15
      const MatrixXd G = grasp_matrix(R);
      const Vec6 G_Fe = G * Fe;
      MatrixXd M = MatrixXd::Zero(6, 6);
      M.topLeftCorner<3, 3>() = mass * Mat3::Identity();
      const Mat3 I_w = R * inertia * R.transpose();
      M.bottomRightCorner<3, 3>() = I_w;
      Vec6 F_w;
      F_w << Vec3::Zero(), omega.cross(I_w * omega);
      Vec6 F_hat;
      if (!orientation.euler) {  // (x_G, log(R_des R^T)), the estimate a wrench from (x_G, R) samples
        VectorXd xs(12), xds(6);
        xs.head<3>() = x.head<3>();
        for (int r = 0; r < 3; ++r) xs.segment<3>(3 + 3 * r) = R.row(r).transpose();
        xds << xd.head<3>(), omega;
        F_hat = est.estimate(state, est.dim == 12 ? xs : VectorXd(xs.head(6)), xds, M, F_w, F_o, G_Fe, true_force);
        Fc_gen = F_hat;
        const Motion des = object_motion(x_des, xd_des, xdd_des);
        Vec6 e, ed, a_des;
        e << des.p - x.head<3>(), pinocchio::log3(Mat3(des.R * R.transpose()));  // matrix_error
        ed << des.v - xd.head<3>(), des.w - omega;
        a_des << des.a, des.al;
        acc = a_des + (K_d.cwiseProduct(ed) + K_p.cwiseProduct(e) + F_hat).cwiseQuotient(M_d);
      } else {  // Euler angles: Eq. 7 in (x_G, delta)
        orientation.check(delta, "the object", name, t);
        const Mat3 S = euler_rate_matrix(delta);
        const Vec3 Sdot_rate = euler_rate_matrix_dot(delta, delta_rate) * delta_rate;
        MatrixXd T = MatrixXd::Identity(6, 6);
        T.bottomRightCorner<3, 3>() = S;
        const MatrixXd M_gen = T.transpose() * M * T;
        Vec6 Sdot_full;
        Sdot_full << Vec3::Zero(), Sdot_rate;
        const Vec6 F_w_gen = T.transpose() * (F_w + M * Sdot_full);
        Fc_gen = est.estimate(state, x, xd, M_gen, F_w_gen, T.transpose() * F_o, T.transpose() * G_Fe, T.transpose() * true_force);
        const Vec6 e = x_des - x, ed = xd_des - xd;
        const Vec6 a_gen = xdd_des + (K_d.cwiseProduct(ed) + K_p.cwiseProduct(e) + Fc_gen).cwiseQuotient(M_d);
        acc << a_gen.head<3>(), S * a_gen.tail<3>() + Sdot_rate;
        F_hat << Fc_gen.head<3>(), S.transpose().partialPivLu().solve(Vec3(Fc_gen.tail<3>()));
      }
      Fc_hat = F_hat;
      MatrixXd GW = G * W.cwiseInverse().asDiagonal();
      MatrixXd A = GW * G.transpose();
      LUSolve s(A);
      s.require_regular();  // weighted_pseudoinverse's solve
      MatrixXd G_pinv = s.lu.solve(GW).transpose();
      F_e_req = G_pinv * (M * acc + F_w - (F_hat + F_o));
      if (has_F_int) F_e_req = F_e_req + F_int - G_pinv * (G * F_int);
    } else {
      Fc_hat = VectorXd::Constant(6, std::numeric_limits<double>::quiet_NaN());
    }

    robot.update(q, v);
    VectorXd x_t, Jdv;
    MatrixXd J;
    task_jacobian(x_t, J, Jdv);
    const MatrixXd H = robot.H();
    const VectorXd v_t = J * v;
    VectorXd a_t, wrench;
    if (kind == 0) {  // MIC: every body the target impedance with U_fc Fc_hat; F_e,req in the end-effector rows
      VectorXd xt_des, vt_des, at_des;
      task_desired(x_des, xd_des, xdd_des, xt_des, vt_des, at_des);
      a_t = task_impedance(t, xt_des, vt_des, at_des, x_t, v_t, task_contact(Fc_gen));
      wrench = task_wrench(F_e_req);
    } else if (kind == 2) {  // IC: each end-effector's own interaction wrench, F_ext = -F_e
      VectorXd xt_des, vt_des, at_des;
      task_desired(x_des, xd_des, xdd_des, xt_des, vt_des, at_des);
      const VectorXd F_ext = task_wrench(-Fe);
      a_t = task_impedance(t, xt_des, vt_des, at_des, x_t, v_t, task_generalised(F_ext, x_t));
      wrench = -F_ext;
    } else {  // OIC: the end-effector accelerations the commanded object motion implies (grasp_point_accelerations)
      const int na = static_cast<int>(grasp_points.rows());
      VectorXd pts(6 * na);
      for (int i = 0; i < na; ++i) {
        const Vec3 r = R * Vec3(grasp_points.row(i).transpose());
        pts.segment<3>(6 * i) = acc.head<3>() + acc.tail<3>().cross(r) + omega.cross(omega.cross(r));
        pts.segment<3>(6 * i + 3) = acc.tail<3>();
      }
      const int n_ee = static_cast<int>(ee_index.size());
      a_t.resize(n_base_rows + n_ee);
      for (int i = 0; i < n_ee; ++i) a_t(n_base_rows + i) = pts(ee_index[i]);
      if (n_base_rows) {  // hold the base with the target impedance, no force term
        VectorXd hold = x_t;
        hold.head(n_base_rows) = base_hold;
        const VectorXd zero = VectorXd::Zero(x_t.size());
        const VectorXd a_base = task_impedance(t, hold, zero, zero, x_t, v_t, zero, 1);
        a_t.head(n_base_rows) = a_base.head(n_base_rows);
      }
      wrench = task_wrench(F_e_req);
    }
    return command(t, H, robot.data.nle, J, Jdv, a_t, wrench, q, v);
  }
};

// --- the 3-D record (micbench/sim/records.py SpatialRecord._log) ----------------------------------------------------

struct SpatialLogTerms {
  Orientation orientation;
  std::vector<Mat3> R_rel;  // the record's: each end-effector's orientation relative to the object at t = 0
  MatrixXd grasp_points;
  std::vector<int> rigid;
  bool base_moves = false;
  Vec3 base_p = Vec3::Zero();
  Mat3 base_R = Mat3::Identity();
  RowMatrixXd x_des, xd_des, xdd_des;  // the scenario's trajectory at the sample times
  int columns = 0, n_bodies = 0;

  explicit SpatialLogTerms(const py::dict & spec) {
    orientation.euler = get<std::string>(spec, "orientation") == "euler";
    for (auto item : spec["R_rel"].cast<py::list>()) R_rel.push_back(item.cast<Mat3>());
    grasp_points = get<MatrixXd>(spec, "grasp_points");
    rigid = get<std::vector<int>>(spec, "rigid");
    base_moves = get<bool>(spec, "base_moves");
    base_p = get<Vec3>(spec, "base_hold_p");
    base_R = get<Mat3>(spec, "base_hold_R");
    x_des = get<RowMatrixXd>(spec, "x_des");
    xd_des = get<RowMatrixXd>(spec, "xd_des");
    xdd_des = get<RowMatrixXd>(spec, "xdd_des");
    columns = get<int>(spec, "columns");
    n_bodies = 1 + static_cast<int>(R_rel.size()) + (base_moves ? 1 : 0);
  }

  // Orientation.body_errors and SpatialRecord._errors: a body's (e, ed, edd) in the representation's coordinates
  void errors(const Motion & m, const Motion & d, double * out) const {
    Vec3 e_rot, ed_rot, edd_rot;
    if (!orientation.euler) {
      e_rot = pinocchio::log3(Mat3(d.R * m.R.transpose()));
      ed_rot = d.w - m.w;
      edd_rot = d.al - m.al;
    } else {
      const Vec3 c = pinocchio::rpy::matrixToRpy(m.R), c_des = pinocchio::rpy::matrixToRpy(d.R);
      e_rot = wrap_angles(c_des - c);
      if (std::min(std::abs(std::cos(c(1))), std::abs(std::cos(c_des(1)))) < 1e-9) {
        ed_rot.setConstant(std::numeric_limits<double>::quiet_NaN());
        edd_rot = ed_rot;
      } else {
        const Vec3 rate = euler_rates(c, m.w), rate_des = euler_rates(c_des, d.w);
        ed_rot = rate_des - rate;
        edd_rot = orientation.coordinate_acceleration(c_des, rate_des, d.al) - orientation.coordinate_acceleration(c, rate, m.al);
      }
    }
    Eigen::Map<Vec6>{out} << d.p - m.p, e_rot;
    Eigen::Map<Vec6>{out + 6} << d.v - m.v, ed_rot;
    Eigen::Map<Vec6>{out + 12} << d.a - m.a, edd_rot;
  }

  static double angle(const Mat3 & R) { return pinocchio::log3(R).norm(); }

  // row k (the logged columns, NaN for the residuals) and the bodies' residual terms (n_bodies x (e, ed, edd, F) x 6)
  void log(int k, double t, const VectorXd & x, const VectorXd & xd, const VectorXd & xdd, const VectorXd & Fc,
           const VectorXd & Fc_est, double drift, const VectorXd & u, const VectorXd & u_cmd, const std::vector<Motion> & ee,
           const std::vector<VectorXd> & forces, const Motion * base, const MatrixXd & contact_points, double * row,
           double * terms) const {
    const Vec6 xdes = x_des.row(k).transpose(), xddes = xd_des.row(k).transpose(), xdddes = xdd_des.row(k).transpose();
    const Motion des = object_motion(xdes, xddes, xdddes);
    const Vec3 delta = x.tail<3>();
    const Mat3 S_x = euler_rate_matrix(delta), Sd_x = euler_rate_matrix_dot(delta, xd.tail<3>());
    const Motion obj{x.head<3>(), rpy_matrix(delta), xd.head<3>(), S_x * xd.tail<3>(), xdd.head<3>(),
                     S_x * xdd.tail<3>() + Sd_x * xd.tail<3>()};
    Vec6 Fc_gen = Fc;
    if (orientation.euler) Fc_gen.tail<3>() = S_x.transpose() * Fc.tail<3>();
    if (orientation.euler) {
      Eigen::Map<Vec6>{terms} = xdes - x;
      Eigen::Map<Vec6>{terms + 6} = xddes - xd;
      Eigen::Map<Vec6>{terms + 12} = xdddes - xdd;
    } else {
      errors(obj, des, terms);
    }
    Eigen::Map<Vec6>{terms + 18} = Fc_gen;
    int c = 0;
    auto put = [&](const VectorXd & a) { for (Eigen::Index i = 0; i < a.size(); ++i) row[c++] = a(i); };
    row[c++] = t;
    put(x);
    put(xdes - x);
    put(xddes - xd);
    put(xdddes - xdd);
    row[c++] = angle(des.R * obj.R.transpose());
    put(Fc);
    put(Fc_est);
    row[c++] = drift;
    put(u);
    put(u_cmd);
    const int na = static_cast<int>(ee.size());
    std::vector<Motion> desired(na);
    for (int a = 0; a < na; ++a) {
      desired[a] = point_motion(des, grasp_points.row(a).transpose());
      put(ee[a].p);
      put(Vec3(pinocchio::rpy::matrixToRpy(ee[a].R)));
    }
    for (int a = 0; a < na; ++a) {
      const Mat3 R_eff = ee[a].R * R_rel[a].transpose();
      put(Vec3(desired[a].p - ee[a].p));
      row[c++] = angle(des.R * R_eff.transpose());
      Motion m = ee[a];
      m.R = R_eff;
      double * body = terms + 24 * (1 + a);
      errors(m, desired[a], body);
      Eigen::Map<Vec6>{body + 18} = Fc_gen;
      if (!rigid[a]) Eigen::Map<Vec6>{body + 18}.tail<3>().setZero();
    }
    for (int a = 0; a < na; ++a) put(forces[a].head<3>());
    if (base_moves) {
      put(base->p);
      put(Vec3(pinocchio::rpy::matrixToRpy(base->R)));
      put(Vec3(base_p - base->p));
      row[c++] = angle(base_R * base->R.transpose());
      const Vec3 z = Vec3::Zero();
      double * body = terms + 24 * (n_bodies - 1);
      errors(*base, Motion{base_p, base_R, z, z, z, z}, body);
      Eigen::Map<Vec6>{body + 18} = Fc_gen;
    }
    for (int i = 0; i < n_bodies; ++i) row[c++] = std::numeric_limits<double>::quiet_NaN();
    for (Eigen::Index r = 0; r < contact_points.rows(); ++r)
      for (int j = 0; j < 3; ++j) row[c++] = contact_points(r, j);
    if (c != columns) throw std::logic_error("micbench engine: the 3-D record's row has " + std::to_string(c) + " columns, not " +
                                             std::to_string(columns));
  }
};

// --- what _engine.cpp calls ------------------------------------------------------------------------------------------

struct PlanarLaw : Controller { using Controller::Controller; };
struct SpatialLaw : Controller3 { using Controller3::Controller3; };

std::shared_ptr<PlanarLaw> make_planar_law(const py::dict & spec) { return std::make_shared<PlanarLaw>(spec); }

VectorXd planar_law_step(PlanarLaw & law, double t, const VectorXd & q, const VectorXd & v, const Vec3 & x, const Vec3 & xd,
                         const std::vector<VectorXd> & grasp_forces, const Vec3 & true_force, VectorXd & state, const Vec3 & x_des,
                         const Vec3 & xd_des, const Vec3 & xdd_des, const VectorXd & xt_des, const VectorXd & vt_des,
                         const VectorXd & at_des, Vec3 & Fc_hat) {
  return law.step(t, q, v, x, xd, grasp_forces, true_force, state, x_des, xd_des, xdd_des, xt_des, vt_des, at_des, Fc_hat);
}
struct SpatialLog : SpatialLogTerms { using SpatialLogTerms::SpatialLogTerms; };

std::shared_ptr<SpatialLaw> make_spatial_law(const py::dict & spec) { return std::make_shared<SpatialLaw>(spec); }

VectorXd spatial_law_step(SpatialLaw & law, double t, const VectorXd & q, const VectorXd & v, const VectorXd & x,
                          const VectorXd & xd, const std::vector<VectorXd> & grasp_forces, const VectorXd & true_force,
                          VectorXd & state, const Vec6 & x_des, const Vec6 & xd_des, const Vec6 & xdd_des, VectorXd & Fc_hat) {
  return law.step(t, q, v, x, xd, grasp_forces, true_force, state, x_des, xd_des, xdd_des, Fc_hat);
}

std::shared_ptr<SpatialLog> make_spatial_log(const py::dict & spec) { return std::make_shared<SpatialLog>(spec); }
int spatial_log_columns(const SpatialLog & log) { return log.columns; }
int spatial_log_bodies(const SpatialLog & log) { return log.n_bodies; }
bool spatial_log_base_moves(const SpatialLog & log) { return log.base_moves; }

void spatial_log_row(const SpatialLog & log, int k, double t, const VectorXd & x, const VectorXd & xd, const VectorXd & xdd,
                     const VectorXd & Fc, const VectorXd & Fc_est, double drift, const VectorXd & u, const VectorXd & u_cmd,
                     const std::vector<Motion> & ee, const std::vector<VectorXd> & forces, const Motion * base,
                     const MatrixXd & contact_points, double * row, double * terms) {
  log.log(k, t, x, xd, xdd, Fc, Fc_est, drift, u, u_cmd, ee, forces, base, contact_points, row, terms);
}

}  // namespace micbench_engine
