// micbench's compiled loop: the planar plant, the built-in controllers (MIC, OIC, IC), their
// contact-force estimators and the sampled loop of micbench/sim.py, in C++ on Pinocchio's
// own algorithms (the Python plant calls them through its bindings; see dynamics_terms for the one
// place where the set of algorithms differs, not the quantities).
//
// It is an engine, not a second model: every constant comes from the Python objects
// (micbench/fastloop.py reads them off the Plant and the Controller and passes them here), and
// the model is rebuilt joint by joint and frame by frame from the Python Pinocchio model, so
// frame ids, inertias and placements are the same numbers. What is here is only what the Python
// hot path does per sample: Plant._terms/_qdd/solve, sim._rk_step, Controller.step of the three
// built-ins and the estimators of controllers/estimators.py. tests/test_engine.py runs every
// scenario on both engines and compares them sample by sample.
//
// Header-only Pinocchio (no PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION): the extension links to no
// Pinocchio library, so it does not depend on the ABI of the installed `pin` wheel.

#include "engine.hpp"

#ifndef MICBENCH_MIRRORED_SOURCES
#define MICBENCH_MIRRORED_SOURCES ""
#endif

namespace micbench_engine {

// the model, rebuilt from the Python model's joints, bodies and frames (same order, same ids)
Model build_model(const py::dict & spec) {
  Model model;
  auto joints = spec["joints"].cast<py::list>();
  for (auto item : joints) {
    auto j = item.cast<py::dict>();
    std::string type = get<std::string>(j, "type");
    int parent = get<int>(j, "parent");
    Eigen::Matrix4d P = get<Eigen::Matrix4d>(j, "placement");
    pinocchio::SE3 placement(P.topLeftCorner<3, 3>(), P.topRightCorner<3, 1>());
    std::string name = get<std::string>(j, "name");
    pinocchio::JointIndex id;
    if (type == "PX") id = model.addJoint(parent, pinocchio::JointModelPX(), placement, name);
    else if (type == "PY") id = model.addJoint(parent, pinocchio::JointModelPY(), placement, name);
    else if (type == "RZ") id = model.addJoint(parent, pinocchio::JointModelRZ(), placement, name);
    else if (type == "RX") id = model.addJoint(parent, pinocchio::JointModelRX(), placement, name);
    else if (type == "RY") id = model.addJoint(parent, pinocchio::JointModelRY(), placement, name);
    else if (type == "RevoluteUnaligned")
      id = model.addJoint(parent, pinocchio::JointModelRevoluteUnaligned(get<Vec3>(j, "axis")), placement, name);
    else if (type == "Translation") id = model.addJoint(parent, pinocchio::JointModelTranslation(), placement, name);
    else if (type == "SphericalZYX") id = model.addJoint(parent, pinocchio::JointModelSphericalZYX(), placement, name);
    else if (type == "FreeFlyer") id = model.addJoint(parent, pinocchio::JointModelFreeFlyer(), placement, name);
    else throw std::invalid_argument("micbench engine: unsupported joint type " + type);
    Vec3 lever = get<Vec3>(j, "lever");
    Eigen::Matrix3d I = get<Eigen::Matrix3d>(j, "inertia");
    model.inertias[id] = pinocchio::Inertia(get<double>(j, "mass"), lever, I);
  }
  auto frames = spec["frames"].cast<py::list>();
  for (auto item : frames) {
    auto f = item.cast<py::dict>();
    Eigen::Matrix4d P = get<Eigen::Matrix4d>(f, "placement");
    pinocchio::SE3 placement(P.topLeftCorner<3, 3>(), P.topRightCorner<3, 1>());
    int type = get<int>(f, "type");
    model.addFrame(pinocchio::Frame(get<std::string>(f, "name"), get<int>(f, "parent_joint"), get<int>(f, "parent_frame"),
                                    placement, static_cast<pinocchio::FrameType>(type)));
  }
  Eigen::Matrix<double, 6, 1> g = get<Eigen::Matrix<double, 6, 1>>(spec, "gravity");
  model.gravity = pinocchio::Motion(g);
  return model;
}

// What the plant and the controllers' model read at (q, v): the same quantities as the Python side's
// pinocchio.computeAllTerms + updateFramePlacements (M's upper triangle, nle, joint placements and Jacobians,
// frame placements, the velocities and bias accelerations behind getFrameClassicalAcceleration), from the
// algorithms that compute just these; computeAllTerms also fills the centroidal quantities, the CoM and its
// Jacobian, the energies and dJ, which nothing here reads (and which took half the plant's time)
//
// Two passes over the tree, not four: nonLinearEffects' forward pass already computes every joint's velocity and its
// acceleration with gravity offset, a_gf[i] = a[i] - oMi[i]^-1 g (a[0] = 0, a_gf[0] = -g, and the recursion is linear),
// and crba's world-convention pass computes the joint placements oMi and the world-frame joint Jacobians data.J, which
// is what forwardKinematics(q, v, 0) and computeJointJacobians would compute again (with g = 0 the bias acceleration is
// a_gf itself, bit for bit). ``zero`` is unused (kept for the callers).
void dynamics_terms(const Model & model, Data & data, const VectorXd & q, const VectorXd & v,
                    const VectorXd & zero) {
  (void)zero;
  pinocchio::nonLinearEffects(model, data, q, v);
  pinocchio::crba(model, data, q, pinocchio::Convention::WORLD);
  const bool gravity = !model.gravity.toVector().isZero(0.0);
  for (pinocchio::JointIndex i = 1; i < static_cast<pinocchio::JointIndex>(model.njoints); ++i)
    data.a[i] = gravity ? pinocchio::Motion(data.a_gf[i] + data.oMi[i].actInv(model.gravity)) : data.a_gf[i];
  pinocchio::updateFramePlacements(model, data);
}

// --- the plant (Plant._terms / _qdd / solve of micbench/plant/model.py) --------------------

struct GraspTerm {
  int kind;  // 0 pivot, 1 rigid, 2 rcc (end-effector frame), 3 rcc_inertial
  int fe, fg;
  Vec2 K, B, rest;   // rcc: stiffness, damping; rest offset d0 (inertial) or centre (end-effector frame)
  double rest_angle; // rigid: the relative angle to hold
};

struct WallTerm {
  Vec3 point, normal;  // (in the plane z = 0: its terms read the first two)
  double k, b;
  std::vector<int> frames;
};

struct Terms {
  VectorXd tau_ext;
  MatrixXd Jc;
  VectorXd gamma;
  std::vector<VectorXd> grasp_forces;
  VectorXd contact;         // the walls' wrench about the CM (pose size)
  MatrixXd contact_points;  // (n_contacts, dim)
  double constraint_error;
  MatrixXd Jbb;             // 3-D free-flying base: its frame's Jacobian in its coordinates (6, 6); empty otherwise
};

double frame_angle(const Eigen::Matrix3d & R) { return std::atan2(R(1, 0), R(0, 0)); }

// a frame's planar task terms (RobotModel.ee_terms, and the simulator's log): its pose (x, y, phi), the
// TASK_ROWS of its LOCAL_WORLD_ALIGNED Jacobian (J6: 6 x nv scratch) and of its classical acceleration
void planar_frame_terms(const Model & model, Data & data, int fid, MatrixXd & J6, Vec3 & pose,
                        MatrixXd & J, Vec3 & bias) {
  const auto & M = data.oMf[fid];
  pose = Vec3(M.translation()(0), M.translation()(1), frame_angle(M.rotation()));
  J6.setZero();
  pinocchio::getFrameJacobian(model, data, fid, LWA, J6);
  const auto acc = pinocchio::getFrameClassicalAcceleration(model, data, fid, LWA).toVector();
  J.resize(3, model.nv);
  for (int r = 0; r < 3; ++r) {
    J.row(r) = J6.row(TASK_ROWS[r]);
    bias(r) = acc(TASK_ROWS[r]);
  }
}

struct Plant {
  Model model;
  Data data;
  bool spatial;     // 3-D: the general forms of every term (the plane keeps its closed forms, as the Python plant)
  int dim, pose;    // 2 or 3 position rows; 3 or 6 pose rows
  int nq, nu, n_lambda, n_contacts;
  double bg_d, bg_p;
  std::vector<GraspTerm> grasps;
  std::vector<WallTerm> walls;
  VectorXd tau_external, limit;
  std::vector<int> actuated, robot, object;  // object: the first segment's pose coordinates
  // a flexible object: each segment's pose coordinates and mass, the bushings, how its pose is measured
  std::vector<std::vector<int>> segments;
  std::vector<double> segment_mass;
  struct Bushing { int fa, fb; std::vector<int> ia, ib; Vec3 K, B; Vec3 Kt, Kr, Bt, Br; bool damped; };
  std::vector<Bushing> bushings;
  int measure_segment = -1;   // planar measured_pose "segment": that segment's index; -1 otherwise
  int measured_segment = 0;   // 3-D: the segment whose orientation is measured (and whose pose, unless composite)
  bool composite = false;
  int line_fa = -1, line_fb = -1;  // the grasp line's end frames (the planar composite angle)
  double line_angle0 = 0.0;
  // 3-D: F_o on the first segment (J^T F_o), a free-flying base's wrench (J_bb), rows to reduce, Euler coordinates
  bool has_F_o6 = false, base_wrench = false, reduce_rows = false;
  Vec6 F_o6 = Vec6::Zero();
  int load_frame = -1, base_frame = -1;
  std::vector<int> base_index, joint_index;
  std::vector<std::pair<std::string, int>> free_pitch;  // (body, its pitch coordinate)
  double coordinate_margin = 0.0;
  bool reduced = false;   // the last KKT solve ran on J_c's row space (row_basis: the multipliers' basis)
  MatrixXd row_basis;
  std::vector<std::array<int, 3>> lambda_rows;  // (grasp, first row, end row)
  MatrixXd J6a, J6b, Jw, dJ;  // scratch, sized once
  VectorXd tau, zero;
  double time_kinematics = 0.0, time_kkt = 0.0;  // profile: dynamics_terms; the KKT solves

  explicit Plant(const py::dict & spec) : model(build_model(spec["model"].cast<py::dict>())), data(model) {
    nq = model.nv;
    spatial = get<std::string>(spec, "space") == "spatial";
    dim = spatial ? 3 : 2;
    pose = spatial ? 6 : 3;
    actuated = get<std::vector<int>>(spec, "actuated");
    robot = get<std::vector<int>>(spec, "robot");
    object = get<std::vector<int>>(spec, "object");
    nu = static_cast<int>(actuated.size());
    bg_d = get<double>(spec, "baumgarte_d");
    bg_p = get<double>(spec, "baumgarte_p");
    tau_external = get<VectorXd>(spec, "tau_external");
    limit = get<VectorXd>(spec, "command_limit");
    int row = 0;
    for (auto item : spec["grasps"].cast<py::list>()) {
      auto g = item.cast<py::dict>();
      GraspTerm t;
      std::string kind = get<std::string>(g, "kind");
      t.kind = kind == "pivot" ? 0 : kind == "rigid" ? 1 : kind == "rcc" ? 2 : kind == "rcc_inertial" ? 3 : -1;
      if (t.kind < 0 || (spatial && t.kind > 1)) throw std::invalid_argument("micbench engine: unsupported grasp " + kind);
      t.fe = get<int>(g, "ee_frame");
      t.fg = get<int>(g, "grasp_frame");
      t.K = get<Vec2>(g, "K");
      t.B = get<Vec2>(g, "B");
      t.rest = get<Vec2>(g, "rest");
      t.rest_angle = get<double>(g, "rest_angle");
      if (t.kind <= 1) {  // the space's linear rows, and a weld's angular ones
        int k = t.kind == 0 ? dim : pose;
        lambda_rows.push_back({static_cast<int>(grasps.size()), row, row + k});
        row += k;
      }
      grasps.push_back(t);
    }
    n_lambda = row;
    for (auto item : spec["segments"].cast<py::list>()) segments.push_back(item.cast<std::vector<int>>());
    segment_mass = get<std::vector<double>>(spec, "segment_mass");
    for (auto item : spec["bushings"].cast<py::list>()) {
      auto b = item.cast<py::dict>();
      Bushing t{get<int>(b, "fa"), get<int>(b, "fb"), get<std::vector<int>>(b, "ia"), get<std::vector<int>>(b, "ib"),
                Vec3::Zero(), Vec3::Zero(), Vec3::Zero(), Vec3::Zero(), Vec3::Zero(), Vec3::Zero(), false};
      const VectorXd K = get<VectorXd>(b, "K"), B = get<VectorXd>(b, "B");
      if (spatial) {
        t.Kt = K.head<3>(); t.Kr = K.tail<3>(); t.Bt = B.head<3>(); t.Br = B.tail<3>();
        t.damped = get<bool>(b, "damped");
      } else {
        t.K = K; t.B = B;
      }
      bushings.push_back(t);
    }
    measure_segment = get<int>(spec, "measure_segment");
    measured_segment = get<int>(spec, "measured_segment");
    composite = get<bool>(spec, "composite");
    line_fa = get<int>(spec, "line_fa");
    line_fb = get<int>(spec, "line_fb");
    line_angle0 = get<double>(spec, "line_angle0");
    n_contacts = 0;
    for (auto item : spec["walls"].cast<py::list>()) {
      auto w = item.cast<py::dict>();
      WallTerm t;
      const VectorXd point = get<VectorXd>(w, "point"), normal = get<VectorXd>(w, "normal");
      t.point = Vec3::Zero();
      t.normal = Vec3::Zero();
      t.point.head(point.size()) = point;
      t.normal.head(normal.size()) = normal;
      t.k = get<double>(w, "stiffness");
      t.b = get<double>(w, "damping");
      t.frames = get<std::vector<int>>(w, "frames");
      n_contacts += static_cast<int>(t.frames.size());
      walls.push_back(t);
    }
    if (spatial) {
      has_F_o6 = get<bool>(spec, "has_F_o6");
      F_o6 = get<Vec6>(spec, "F_o6");
      load_frame = get<int>(spec, "load_frame");
      base_wrench = get<bool>(spec, "base_wrench");
      base_frame = get<int>(spec, "base_frame");
      base_index = get<std::vector<int>>(spec, "base_index");
      joint_index = get<std::vector<int>>(spec, "joint_index");
      reduce_rows = get<bool>(spec, "reduce_rows");
      for (auto item : spec["free_pitch"].cast<py::list>()) {
        auto pair = item.cast<py::tuple>();
        free_pitch.emplace_back(pair[0].cast<std::string>(), pair[1].cast<int>());
      }
      coordinate_margin = get<double>(spec, "coordinate_margin");
    }
    J6a = MatrixXd::Zero(6, nq);
    J6b = MatrixXd::Zero(6, nq);
    Jw = MatrixXd::Zero(6, nq);
    dJ = MatrixXd::Zero(6, nq);
    tau = VectorXd::Zero(nq);
    zero = VectorXd::Zero(nq);
  }

  void frame_jacobian(int fid, MatrixXd & J) {
    J.setZero();
    pinocchio::getFrameJacobian(model, data, fid, LWA, J);
  }

  // every torque-independent term at (q, v); ``full`` adds the sensors' extras
  void terms(const VectorXd & q, const VectorXd & v, bool full, Terms & out) {
    if (spatial) return terms_spatial(q, v, full, out);
    const auto tick = std::chrono::steady_clock::now();
    dynamics_terms(model, data, q, v, zero);
    time_kinematics += seconds_since(tick);
    out.tau_ext = tau_external;
    out.Jc.resize(n_lambda, nq);
    out.gamma.resize(n_lambda);
    if (full) out.grasp_forces.assign(grasps.size(), VectorXd());  // (the integrator's stages need none)
    double err2 = 0.0;
    int row = 0;
    for (std::size_t i = 0; i < grasps.size(); ++i) {
      const GraspTerm & g = grasps[i];
      frame_jacobian(g.fe, J6a);
      frame_jacobian(g.fg, J6b);
      const auto & Me = data.oMf[g.fe];
      const auto & Mg = data.oMf[g.fg];
      if (g.kind == 2) {  // RCC on the wrist: its compliance centre is fixed in the end-effector frame
        Vec2 pe = Me.translation().head<2>(), pg = Mg.translation().head<2>();
        Vec2 arm = Me.rotation().topLeftCorner<2, 2>() * g.rest;
        Vec2 pc = pe + arm;
        MatrixXd J_centre = J6a.topRows(2);
        J_centre.row(0) += -arm(1) * J6a.row(5);
        J_centre.row(1) += arm(0) * J6a.row(5);
        Vec2 f = g.K.cwiseProduct(pc - pg) + g.B.cwiseProduct((J_centre - J6b.topRows(2)) * v);
        Vec2 r = pg - pe;
        MatrixXd Jf = J6b.topRows(2) - J6a.topRows(2);
        Jf.row(0) -= -r(1) * J6a.row(5);
        Jf.row(1) -= r(0) * J6a.row(5);
        out.tau_ext.noalias() += Jf.transpose() * f;
        if (full) out.grasp_forces[i] = f;
        continue;
      }
      dJ = J6a - J6b;
      double g0 = Me.translation()(0) - Mg.translation()(0);
      double g1 = Me.translation()(1) - Mg.translation()(1);
      const Eigen::Matrix<double, 6, 1> dv = dJ * v;
      if (g.kind == 3) {  // the spec's RCC: f = K (p_E - p_g - d0) + B (v_E - v_g), d0 inertial
        Vec2 f(g.K(0) * (g0 - g.rest(0)) + g.B(0) * dv(0), g.K(1) * (g1 - g.rest(1)) + g.B(1) * dv(1));
        out.tau_ext.noalias() -= dJ.topRows(2).transpose() * f;
        if (full) out.grasp_forces[i] = f;
        continue;
      }
      pinocchio::Motion drift = pinocchio::getFrameClassicalAcceleration(model, data, g.fe, LWA)
                                - pinocchio::getFrameClassicalAcceleration(model, data, g.fg, LWA);
      const auto a = drift.toVector();
      if (full) err2 += g0 * g0 + g1 * g1;
      out.Jc.row(row) = dJ.row(0);
      out.Jc.row(row + 1) = dJ.row(1);
      out.gamma(row) = a(0) + bg_d * dv(0) + bg_p * g0;
      out.gamma(row + 1) = a(1) + bg_d * dv(1) + bg_p * g1;
      row += 2;
      if (g.kind == 1) {
        double ang_err = wrap_angle(frame_angle(Me.rotation()) - frame_angle(Mg.rotation()) - g.rest_angle);
        if (full) err2 += ang_err * ang_err;
        out.Jc.row(row) = dJ.row(5);
        out.gamma(row) = a(5) + bg_d * dv(5) + bg_p * ang_err;
        row += 1;
      }
    }
    if (full) {
      out.contact = VectorXd::Zero(3);
      out.contact_points.resize(n_contacts, 2);
    }
    int c = 0;
    for (const WallTerm & w : walls) {
      const Vec2 w_point = w.point.head<2>(), w_normal = w.normal.head<2>();
      for (int fid : w.frames) {
        Vec2 p = data.oMf[fid].translation().head<2>();
        if (full) out.contact_points.row(c) = p.transpose();
        double depth = (w_point - p).dot(w_normal);
        if (depth > 0.0) {
          frame_jacobian(fid, Jw);
          double fn = std::max(w.k * depth - w.b * (Jw.topRows(2) * v).dot(w_normal), 0.0);  // unilateral
          if (fn > 0.0) {
            Vec2 f = fn * w_normal;
            out.tau_ext.noalias() += Jw.topRows(2).transpose() * f;
            if (full) {
              Vec2 r = p - composite_cm(q);
              out.contact += Vec3(f(0), f(1), r(0) * f(1) - r(1) * f(0));
            }
          }
        }
        ++c;
      }
    }
    for (const Bushing & b : bushings) {  // Plant._terms: the exact gradient of the bushing's energy
      frame_jacobian(b.fa, J6a);
      frame_jacobian(b.fb, J6b);
      const Eigen::Matrix2d Ra = data.oMf[b.fa].rotation().topLeftCorner<2, 2>();
      const Vec2 d = Ra.transpose() * (data.oMf[b.fb].translation().head<2>() - data.oMf[b.fa].translation().head<2>());
      const Vec2 dd = Ra.transpose() * ((J6b.topRows(2) - J6a.topRows(2)) * v);
      const Vec2 f = Ra * (b.K.head<2>().cwiseProduct(d) + b.B.head<2>().cwiseProduct(dd));
      out.tau_ext.noalias() += (J6a.topRows(2) - J6b.topRows(2)).transpose() * f;
      const double bend = b.K(2) * (q(b.ib[2]) - q(b.ia[2])) + b.B(2) * (v(b.ib[2]) - v(b.ia[2]));
      out.tau_ext(b.ib[2]) -= bend;
      out.tau_ext(b.ia[2]) += bend + d(0) * d(1) * (b.K(1) - b.K(0));
    }
    out.constraint_error = std::sqrt(err2);
  }

  // Plant._terms in 3-D: the general forms (a weld's angular rows R_g log3(R_g^T R_e), walls as planes, the bushings'
  // potential gradient with log3 and Jlog3, F_o through its segment's Jacobian, a free-flying base's wrench Jacobian)
  void terms_spatial(const VectorXd & q, const VectorXd & v, bool full, Terms & out) {
    const auto tick = std::chrono::steady_clock::now();
    dynamics_terms(model, data, q, v, zero);
    time_kinematics += seconds_since(tick);
    out.tau_ext = tau_external;
    if (has_F_o6) {  // F_o about the CM, world frame: generalised force J^T F_o
      frame_jacobian(load_frame, J6a);
      out.tau_ext.noalias() += J6a.transpose() * F_o6;
    }
    out.Jc.resize(n_lambda, nq);
    out.gamma.resize(n_lambda);
    if (full) out.grasp_forces.assign(grasps.size(), VectorXd());
    double err2 = 0.0;
    int row = 0;
    for (const GraspTerm & g : grasps) {  // (pivots and welds: the only grasps in 3-D)
      frame_jacobian(g.fe, J6a);
      frame_jacobian(g.fg, J6b);
      const auto & Me = data.oMf[g.fe];
      const auto & Mg = data.oMf[g.fg];
      dJ = J6a - J6b;
      const Vec6 dv = dJ * v;
      const Vec6 a = (pinocchio::getFrameClassicalAcceleration(model, data, g.fe, LWA)
                      - pinocchio::getFrameClassicalAcceleration(model, data, g.fg, LWA)).toVector();
      for (int k = 0; k < 3; ++k) {
        const double ek = Me.translation()(k) - Mg.translation()(k);
        out.gamma(row + k) = a(k) + bg_d * dv(k) + bg_p * ek;
        if (full) err2 += ek * ek;
      }
      out.Jc.middleRows(row, 3) = dJ.topRows(3);
      row += 3;
      if (g.kind == 1) {  // the angular violation log3(R_g^T R_e), in the world frame
        const Eigen::Matrix3d Rg = Mg.rotation();
        const Vec3 angular = Rg * pinocchio::log3(Eigen::Matrix3d(Rg.transpose() * Me.rotation()));
        for (int r = 0; r < 3; ++r) {
          out.gamma(row + r) = a(3 + r) + bg_d * dv(3 + r) + bg_p * angular(r);
          if (full) err2 += angular(r) * angular(r);
        }
        out.Jc.middleRows(row, 3) = dJ.bottomRows(3);
        row += 3;
      }
    }
    if (full) {
      out.contact = VectorXd::Zero(6);
      out.contact_points.resize(n_contacts, 3);
    }
    int c = 0;
    bool have_cm = false;
    Vec3 x_G = Vec3::Zero();
    for (const WallTerm & w : walls) {
      for (int fid : w.frames) {
        const Vec3 p = data.oMf[fid].translation();
        if (full) out.contact_points.row(c) = p.transpose();
        const double depth = (w.point - p).dot(w.normal);
        if (depth > 0.0) {
          frame_jacobian(fid, Jw);
          const double fn = std::max(w.k * depth - w.b * (Jw.topRows(3) * v).dot(w.normal), 0.0);  // unilateral
          if (fn > 0.0) {
            const Vec3 f = fn * w.normal;
            out.tau_ext.noalias() += Jw.topRows(3).transpose() * f;
            if (full) {
              if (!have_cm) { x_G = composite_cm3(q); have_cm = true; }
              const Vec3 r = p - x_G;
              out.contact.head<3>() += f;
              out.contact.tail<3>() += r.cross(f);
            }
          }
        }
        ++c;
      }
    }
    for (const Bushing & b : bushings) {  // Plant._bushing_force: the gradient of 0.5 strain^T K strain, and the damper
      const auto & Ma = data.oMf[b.fa];
      const auto & Mb = data.oMf[b.fb];
      const Eigen::Matrix3d Ra = Ma.rotation(), Rb = Mb.rotation(), RaT = Ra.transpose();
      const Vec3 d = RaT * (Mb.translation() - Ma.translation());
      const Eigen::Matrix3d R_ab = RaT * Rb;
      frame_jacobian(b.fa, J6a);
      frame_jacobian(b.fb, J6b);
      dJ = J6b - J6a;
      const Vec3 kd = b.Kt.cwiseProduct(d);
      const Vec3 phi = pinocchio::log3(R_ab);
      Eigen::Matrix3d Jlog;
      pinocchio::Jlog3(R_ab, Jlog);
      Vec3 m = Rb * (Jlog.transpose() * b.Kr.cwiseProduct(phi));
      Vec3 f;
      if (b.damped) {
        const Vec6 rel = dJ * v;
        f = Ra * (kd + b.Bt.cwiseProduct(RaT * rel.head<3>()));
        m = m + Ra * b.Br.cwiseProduct(RaT * rel.tail<3>());
      } else {
        f = Ra * kd;
      }
      Vec6 wrench;
      wrench << f, m;
      out.tau_ext.noalias() -= dJ.transpose() * wrench;
      out.tau_ext.noalias() -= J6a.bottomRows(3).transpose() * (Ra * kd.cross(d));
    }
    if (base_wrench) {  // a free-flying base's command is a wrench (f, n) at its CM: generalised forces J_bb^T (f, n)
      frame_jacobian(base_frame, J6a);
      out.Jbb.resize(6, base_index.size());
      for (std::size_t j = 0; j < base_index.size(); ++j) out.Jbb.col(j) = J6a.col(base_index[j]);
    }
    out.constraint_error = std::sqrt(err2);
  }

  // Plant._composite_cm: the object's CM (the first segment's origin for a rigid object)
  Vec2 composite_cm(const VectorXd & q) const {
    if (segments.size() == 1) return Vec2(q(segments[0][0]), q(segments[0][1]));
    Vec2 sum = Vec2::Zero();
    double total = 0.0;
    for (std::size_t k = 0; k < segments.size(); ++k) {
      sum += segment_mass[k] * Vec2(q(segments[k][0]), q(segments[k][1]));
      total += segment_mass[k];
    }
    return sum / total;
  }

  Vec3 composite_cm3(const VectorXd & q) const {
    auto position = [&](std::size_t k) { return Vec3(q(segments[k][0]), q(segments[k][1]), q(segments[k][2])); };
    if (segments.size() == 1) return position(0);
    Vec3 sum = Vec3::Zero();
    double total = 0.0;
    for (std::size_t k = 0; k < segments.size(); ++k) {
      sum += segment_mass[k] * position(k);
      total += segment_mass[k];
    }
    return sum / total;
  }

  // Plant.object_pose: the measured pose, rate and acceleration (after terms() at (q, v); qdd may be null)
  void object_pose(const VectorXd & q, const VectorXd & v, const VectorXd * qdd, VectorXd & x, VectorXd & xd, VectorXd & xdd) {
    x.resize(pose);
    xd.resize(pose);
    xdd.resize(pose);
    if (spatial) {  // (x, y, z, yaw, pitch, roll) coordinates -> (x, y, z, roll, pitch, yaw); a composite: the CM
      static const int order[6] = {0, 1, 2, 5, 4, 3};
      const auto & seg = segments[measured_segment];
      const VectorXd * z[3] = {&q, &v, qdd};
      VectorXd * out[3] = {&x, &xd, &xdd};
      double total = 0.0;
      for (double mk : segment_mass) total += mk;
      for (int i = 0; i < (qdd ? 3 : 2); ++i) {
        for (int r = 0; r < 6; ++r) (*out[i])(r) = (*z[i])(seg[order[r]]);
        if (composite) {
          Vec3 sum = Vec3::Zero();
          for (std::size_t k = 0; k < segments.size(); ++k)
            sum += (segment_mass[k] / total) * Vec3((*z[i])(segments[k][0]), (*z[i])(segments[k][1]), (*z[i])(segments[k][2]));
          out[i]->head<3>() = sum;
        }
      }
      return;
    }
    if (segments.size() == 1 || measure_segment >= 0) {
      const auto & idx = segments[segments.size() == 1 ? 0 : measure_segment];
      for (int i = 0; i < 3; ++i) {
        x(i) = q(idx[i]);
        xd(i) = v(idx[i]);
        if (qdd) xdd(i) = (*qdd)(idx[i]);
      }
      return;
    }
    double total = 0.0;
    for (double mk : segment_mass) total += mk;
    Vec2 c = Vec2::Zero(), cd = Vec2::Zero(), cdd = Vec2::Zero();
    for (std::size_t k = 0; k < segments.size(); ++k) {
      const double mk = segment_mass[k] / total;
      c += mk * Vec2(q(segments[k][0]), q(segments[k][1]));
      cd += mk * Vec2(v(segments[k][0]), v(segments[k][1]));
      if (qdd) cdd += mk * Vec2((*qdd)(segments[k][0]), (*qdd)(segments[k][1]));
    }
    const Vec2 d = data.oMf[line_fb].translation().head<2>() - data.oMf[line_fa].translation().head<2>();
    frame_jacobian(line_fb, J6b);
    frame_jacobian(line_fa, J6a);
    const MatrixXd J = (J6b - J6a).topRows(2);
    const Vec2 dd = J * v;
    const double n2 = d.dot(d);
    const double cross = d(0) * dd(1) - d(1) * dd(0);
    const double theta0 = q(segments[0][2]);
    x = Vec3(c(0), c(1), theta0 + wrap_angle(std::atan2(d(1), d(0)) - line_angle0 - theta0));
    xd = Vec3(cd(0), cd(1), cross / n2);
    if (qdd) {
      const Vec2 bias = pinocchio::getFrameClassicalAcceleration(model, data, line_fb, LWA).linear().head<2>()
                        - pinocchio::getFrameClassicalAcceleration(model, data, line_fa, LWA).linear().head<2>();
      const Vec2 ddd = J * (*qdd) + bias;
      const double thdd = (d(0) * ddd(1) - d(1) * ddd(0)) / n2 - 2.0 * d.dot(dd) * cross / (n2 * n2);
      xdd = Vec3(cdd(0), cdd(1), thdd);
    }
  }

  // generalised accelerations under command u (the exact grasps' multipliers in data.lambda_c)
  VectorXd qdd(const Terms & t, const VectorXd & u) {
    tau = t.tau_ext;
    if (base_wrench) {
      const int nb = static_cast<int>(base_index.size());
      const VectorXd base = t.Jbb.transpose() * u.head(nb);
      for (int i = 0; i < nb; ++i) tau(base_index[i]) += base(i);
      for (std::size_t j = 0; j < joint_index.size(); ++j) tau(joint_index[j]) += u(nb + static_cast<int>(j));
    } else {
      for (int i = 0; i < nu; ++i) tau(actuated[i]) += u(i);
    }
    reduced = false;
    if (n_lambda) {
      const auto tick = std::chrono::steady_clock::now();
      VectorXd out;
      if (reduce_rows) {  // building.independent_rows: J_c and gamma on J_c's row space when its rows are dependent
        Eigen::JacobiSVD<MatrixXd> svd(t.Jc, Eigen::ComputeThinU);
        const VectorXd sv = svd.singularValues();
        int keep = 0;
        for (Eigen::Index i = 0; i < sv.size(); ++i) keep += sv(i) > 1e-10 * sv(0);
        if (keep < sv.size()) {
          row_basis = svd.matrixU().leftCols(keep);
          reduced = true;
          const MatrixXd Jc_r = row_basis.transpose() * t.Jc;
          const VectorXd gamma_r = row_basis.transpose() * t.gamma;
          out = pinocchio::forwardDynamics(model, data, tau, Jc_r, gamma_r, 0.0);
        }
      }
      if (!reduced) out = pinocchio::forwardDynamics(model, data, tau, t.Jc, t.gamma, 0.0);
      time_kkt += seconds_since(tick);
      return out;
    }
    return symmetric_mass_matrix(data).partialPivLu().solve(tau - data.nle);
  }

  std::vector<VectorXd> solved_grasp_forces(const Terms & t) {
    std::vector<VectorXd> forces = t.grasp_forces;
    const VectorXd lam = reduced ? VectorXd(row_basis * data.lambda_c) : VectorXd(data.lambda_c);
    for (const auto & r : lambda_rows) forces[r[0]] = -lam.segment(r[1], r[2] - r[1]);
    return forces;
  }

  VectorXd acceleration(const VectorXd & q, const VectorXd & v, const VectorXd & u, Terms & scratch) {
    terms(q, v, false, scratch);
    return qdd(scratch, u);
  }

  VectorXd clip(const VectorXd & u) const { return u.cwiseMax(-limit).cwiseMin(limit); }

  // Plant.coordinate_singularity: a free body at its ZYX Euler coordinates' singularity, or ""
  std::string coordinate_singularity(const VectorXd & q) const {
    for (const auto & body : free_pitch) {
      const double pitch = q(body.second);
      if (std::abs(std::cos(pitch)) < coordinate_margin) {
        char buf[64];
        std::snprintf(buf, sizeof buf, "%.2f", pitch * (180.0 / M_PI));
        return body.first + "'s pitch at " + buf + " deg, where the plant's ZYX Euler coordinates are singular (|cos(pitch)| < " +
               fmtg(coordinate_margin) + ")";
      }
    }
    return "";
  }
};

// RobotModel.ee_terms in the plane
void RobotModel::ee_terms(MatrixXd & poses, MatrixXd & J, VectorXd & bias) {
  const int na = static_cast<int>(ee_frames.size());
  poses.resize(na, 3);
  J.resize(3 * na, n);
  bias.resize(3 * na);
  Vec3 pose, b;
  for (int a = 0; a < na; ++a) {
    planar_frame_terms(model, data, ee_frames[a], J6, pose, J3, b);
    poses.row(a) = pose.transpose();
    J.middleRows(3 * a, 3) = J3;
    bias.segment<3>(3 * a) = b;
  }
}

// One frame's motion in the plant: p, R, (v, omega) = J v, (a, alpha) = J qdd + the classical bias
Motion plant_frame_motion(const Model & model, Data & data, int fid, const VectorXd & v, const VectorXd & qdd, MatrixXd & J6) {
  const auto & M = data.oMf[fid];
  J6.setZero();
  pinocchio::getFrameJacobian(model, data, fid, LWA, J6);
  const Vec6 twist = J6 * v;
  const Vec6 a = J6 * qdd + pinocchio::getFrameClassicalAcceleration(model, data, fid, LWA).toVector();
  return {M.translation(), M.rotation(), twist.head<3>(), twist.tail<3>(), a.head<3>(), a.tail<3>()};
}

// --- the sensors (micbench/sensors.py SensorModel) -------------------------------------------

struct Measurement {
  VectorXd q, v;
  VectorXd x, xd;  // (pose size)
  std::vector<VectorXd> grasp_forces;
  VectorXd true_contact_force;
};

struct Sensors {
  bool ideal;
  int delay;  // samples
  VectorXd pose_bias, pose_noise, rate_noise, wrench_bias;  // (pose size)
  double wrench_noise;
  RowMatrixXd normals;  // every standard normal draw of the run, a row per sample (SensorModel.noise_table)
  std::vector<Measurement> ring;  // the last delay + 1 corrupted measurements, by sample index modulo delay + 1
  Measurement first;

  explicit Sensors(const py::dict & spec)
      : ideal(get<bool>(spec, "ideal")), delay(get<int>(spec, "delay")), pose_bias(get<VectorXd>(spec, "pose_bias")),
        pose_noise(get<VectorXd>(spec, "pose_noise")), rate_noise(get<VectorXd>(spec, "rate_noise")),
        wrench_bias(get<VectorXd>(spec, "wrench_bias")), wrench_noise(get<double>(spec, "wrench_noise")),
        normals(get<RowMatrixXd>(spec, "normals")), ring(delay + 1) {}

  // SensorModel.corrupt with sample k's draws, then the delay line: what the controller reads at sample k
  const Measurement & read(int k, const Measurement & truth) {
    Measurement & seen = ring[k % (delay + 1)];
    seen = truth;
    const auto draw = normals.row(k);
    const int P = static_cast<int>(truth.x.size());  // the draws: the pose's P, the rate's P, then each grasp's force
    seen.x = (truth.x + pose_bias) + pose_noise.cwiseProduct(draw.segment(0, P).transpose());
    seen.xd = truth.xd + rate_noise.cwiseProduct(draw.segment(P, P).transpose());
    int c = 2 * P;
    for (std::size_t i = 0; i < truth.grasp_forces.size(); ++i) {
      const auto n = truth.grasp_forces[i].size();
      seen.grasp_forces[i] = (truth.grasp_forces[i] + wrench_bias.head(n)) + wrench_noise * draw.segment(c, n).transpose();
      c += static_cast<int>(n);
    }
    if (k == 0) first = seen;
    return k >= delay ? ring[(k - delay) % (delay + 1)] : first;
  }

  // SensorModel.get_state of the delay line as it stood at the start of sample k (oldest first; empty at k = 0)
  VectorXd delay_line(int k) const {
    std::vector<double> flat;
    for (int j = k - delay; j < k && k > 0; ++j) {
      const Measurement & m = j <= 0 ? first : ring[j % (delay + 1)];
      flat.insert(flat.end(), m.q.data(), m.q.data() + m.q.size());
      flat.insert(flat.end(), m.v.data(), m.v.data() + m.v.size());
      flat.insert(flat.end(), m.x.data(), m.x.data() + m.x.size());
      flat.insert(flat.end(), m.xd.data(), m.xd.data() + m.xd.size());
      for (const auto & f : m.grasp_forces) flat.insert(flat.end(), f.data(), f.data() + f.size());
      flat.insert(flat.end(), m.true_contact_force.data(), m.true_contact_force.data() + m.true_contact_force.size());
    }
    return Eigen::Map<VectorXd>(flat.data(), static_cast<Eigen::Index>(flat.size()));
  }
};

// --- the loop (micbench/sim.py simulate) -----------------------------------------------------

// The controller's part of one sample when the law is Python's (a plug-in, a subclass of a built-in): ``law(k, t, q,
// v, x, xd, grasp_forces, contact_force)`` with what the controller reads (the sensors' corruption and delay applied
// here) returns (status, message, u_cmd, contact_force_estimate); a status other than "ok" ("diverged", "failed")
// stops the run with that message, as the Python loop's guarded_sample does (micbench/sim/loop.py builds ``law``)
struct PythonLaw {
  py::object law;
  std::string status, message;
  // false: the run stops here (status, message)
  bool step(int k, double t, const Measurement & m, VectorXd & u_cmd, VectorXd & Fc_hat) {
    py::gil_scoped_acquire acquire;
    py::list forces;
    for (const auto & f : m.grasp_forces) forces.append(py::cast(f));
    py::tuple r = law(k, t, m.q, m.v, m.x, m.xd, forces, m.true_contact_force);
    status = r[0].cast<std::string>();
    if (status != "ok") {
      message = r[1].cast<std::string>();
      return false;
    }
    u_cmd = r[2].cast<VectorXd>();
    Fc_hat = r[3].cast<VectorXd>();
    return true;
  }
};

py::dict run(const py::dict & plant_spec, const py::dict & ctrl_spec, const py::dict & loop, py::object progress) {
  Plant plant(plant_spec);
  const bool python_law = get<std::string>(ctrl_spec, "kind") == "python";
  std::shared_ptr<PlanarLaw> builtin;
  std::shared_ptr<SpatialLaw> builtin3;  // (3-D)
  PythonLaw law;
  std::string law_name;
  if (python_law) law.law = ctrl_spec["law"];
  else if (plant.spatial) builtin3 = make_spatial_law(ctrl_spec);
  else builtin = make_planar_law(ctrl_spec);
  if (!python_law) law_name = get<std::string>(ctrl_spec, "name");
  const int N = get<int>(loop, "samples");
  const double rate = get<double>(loop, "control_rate");
  const double h = get<double>(loop, "step");
  const int substeps = get<int>(loop, "substeps");
  const std::string method = get<std::string>(loop, "integrator");
  const double divergence_speed = get<double>(loop, "divergence_speed");
  const double divergence_drift = get<double>(loop, "divergence_drift");
  const double control_period = get<double>(loop, "control_period");
  RowMatrixXd tab_x, tab_xd, tab_xdd, tab_pt, tab_vt, tab_at;  // the built-in law's desired motion, tabulated in Python
  if (!python_law) {  // (a Python law computes its own; the 3-D laws compute x~_des from the object's)
    tab_x = get<RowMatrixXd>(loop, "x_des");
    tab_xd = get<RowMatrixXd>(loop, "xd_des");
    tab_xdd = get<RowMatrixXd>(loop, "xdd_des");
    if (!plant.spatial) {
      tab_pt = get<RowMatrixXd>(loop, "xt_des");
      tab_vt = get<RowMatrixXd>(loop, "vt_des");
      tab_at = get<RowMatrixXd>(loop, "at_des");
    }
  }
  VectorXd q = get<VectorXd>(loop, "q0"), v = get<VectorXd>(loop, "v0");
  VectorXd state = get<VectorXd>(loop, "controller_state0");
  Sensors sensors(loop["sensors"].cast<py::dict>());
  int k_started = 0;
  const int n = N + 1, nq = plant.nq, nu = plant.nu;
  const std::vector<int> plant_ee = get<std::vector<int>>(plant_spec, "ee_frames");
  const int n_arms = static_cast<int>(plant_ee.size());
  const int nr = static_cast<int>(plant.robot.size());
  const int P = plant.pose, dim = plant.dim;
  // the planar record's end-effector pose, rate and acceleration (x, y, phi); in 3-D the record's rows themselves
  // (SpatialRecord's columns and its bodies' residual terms: SpatialLog)
  const int planar_ee = plant.spatial ? 0 : n;
  std::shared_ptr<SpatialLog> spatial_log;
  if (plant.spatial) spatial_log = make_spatial_log(loop["record"].cast<py::dict>());
  const int spatial_rows = plant.spatial ? n : 0;
  RowMatrixXd rec_q(n, nq), rec_v(n, nq), rec_qdd(n, nq), rec_u(n, nu), rec_ucmd(n, nu), rec_fc(n, P), rec_est(n, P),
      rec_drift(n, 1), rec_eep(planar_ee, 3 * n_arms), rec_eev(planar_ee, 3 * n_arms), rec_eea(planar_ee, 3 * n_arms),
      rec_rows(spatial_rows, spatial_log ? spatial_log_columns(*spatial_log) : 0),
      rec_terms(spatial_rows, spatial_log ? 24 * spatial_log_bodies(*spatial_log) : 0),
      rec_fe(n, dim * n_arms), rec_cp(n, dim * plant.n_contacts), rec_obj(n, 3 * P);
  VectorXd controller_times(n);  // the controller's part of each sample, s (the metrics' controller_time_*)
  std::vector<Motion> ee_motions(n_arms);
  VectorXd u_held = VectorXd::Zero(nu), state_in = state;
  std::string status = "ok", message;
  int k_done = -1;
  Terms prepared, scratch;
  MatrixXd J6 = MatrixXd::Zero(6, nq), J3;
  Vec3 ee_pose, ee_bias;

  double time_plant = 0.0, time_controller = 0.0, time_record = 0.0;
  const auto loop_start = std::chrono::steady_clock::now();
  {
    py::gil_scoped_release release;
    for (int k = 0; k < n; ++k) {
      const double t = k / rate;
      state_in = state;
      k_started = k;
      // -- one sample (control_sample): sense under the held command, compute, clip
      auto tick = std::chrono::steady_clock::now();
      plant.terms(q, v, true, prepared);
      VectorXd qdd_sensed = plant.qdd(prepared, u_held);
      std::vector<VectorXd> sensed_forces = plant.solved_grasp_forces(prepared);
      VectorXd x_obj, xd_obj, xdd_unused;
      plant.object_pose(q, v, nullptr, x_obj, xd_obj, xdd_unused);
      VectorXd q_r(nr), v_r(nr);
      for (int i = 0; i < nr; ++i) { q_r(i) = q(plant.robot[i]); v_r(i) = v(plant.robot[i]); }
      Measurement truth{q_r, v_r, x_obj, xd_obj, sensed_forces, prepared.contact};
      const Measurement & m = sensors.ideal ? truth : sensors.read(k, truth);
      VectorXd Fc_hat;
      VectorXd u_cmd;
      time_plant += seconds_since(tick);
      tick = std::chrono::steady_clock::now();
      if (python_law) {
        if (!law.step(k, t, m, u_cmd, Fc_hat)) {
          status = law.status;
          message = law.message;
          break;
        }
      } else {
        try {
          if (builtin3) {
            u_cmd = spatial_law_step(*builtin3, t, m.q, m.v, m.x, m.xd, m.grasp_forces, m.true_contact_force, state,
                                     tab_x.row(k).transpose(), tab_xd.row(k).transpose(), tab_xdd.row(k).transpose(), Fc_hat);
          } else {
            Vec3 estimate;
            u_cmd = planar_law_step(*builtin, t, m.q, m.v, m.x, m.xd, m.grasp_forces, m.true_contact_force, state,
                                    tab_x.row(k).transpose(), tab_xd.row(k).transpose(), tab_xdd.row(k).transpose(),
                                    tab_pt.row(k).transpose(), tab_vt.row(k).transpose(), tab_at.row(k).transpose(), estimate);
            Fc_hat = estimate;
          }
          if (!u_cmd.allFinite())
            throw NumericalFailure(law_name + " returned a non-finite command (a singular matrix in its model?)");
        } catch (const NumericalFailure & exc) {
          status = "diverged";
          message = "diverged at t = " + fmt3(t) + " s: " + exc.what();
          break;
        }
      }
      controller_times(k) = seconds_since(tick);
      time_controller += controller_times(k);
      tick = std::chrono::steady_clock::now();
      VectorXd u = plant.clip(u_cmd);
      VectorXd qdd = plant.qdd(prepared, u);  // just after the new command (RK's first stage)
      time_plant += seconds_since(tick);
      tick = std::chrono::steady_clock::now();

      // -- log: the plant's truth at t_k
      rec_q.row(k) = q.transpose();
      VectorXd x_rec, xd_rec, xdd_rec;
      plant.object_pose(q, v, &qdd, x_rec, xd_rec, xdd_rec);
      rec_obj.row(k) << x_rec.transpose(), xd_rec.transpose(), xdd_rec.transpose();
      rec_v.row(k) = v.transpose();
      rec_qdd.row(k) = qdd.transpose();
      rec_u.row(k) = u.transpose();
      rec_ucmd.row(k) = u_cmd.transpose();
      rec_fc.row(k) = prepared.contact.transpose();
      rec_est.row(k) = Fc_hat.transpose();
      rec_drift(k, 0) = prepared.constraint_error;
      for (int a = 0; a < n_arms; ++a) {
        if (plant.spatial) {
          ee_motions[a] = plant_frame_motion(plant.model, plant.data, plant_ee[a], v, qdd, J6);
        } else {
          planar_frame_terms(plant.model, plant.data, plant_ee[a], J6, ee_pose, J3, ee_bias);
          rec_eep.block<1, 3>(k, 3 * a) = ee_pose.transpose();
          rec_eev.block<1, 3>(k, 3 * a) = (J3 * v).transpose();
          rec_eea.block<1, 3>(k, 3 * a) = (J3 * qdd + ee_bias).transpose();
        }
        for (int r = 0; r < dim; ++r) rec_fe(k, dim * a + r) = sensed_forces[a](r);
      }
      for (int c = 0; c < plant.n_contacts; ++c)
        for (int r = 0; r < dim; ++r) rec_cp(k, dim * c + r) = prepared.contact_points(c, r);
      if (spatial_log) {
        Motion base;
        if (spatial_log_base_moves(*spatial_log)) base = plant_frame_motion(plant.model, plant.data, plant.base_frame, v, qdd, J6);
        spatial_log_row(*spatial_log, k, t, x_rec, xd_rec, xdd_rec, prepared.contact, Fc_hat, prepared.constraint_error, u, u_cmd,
                        ee_motions, sensed_forces, &base, prepared.contact_points, rec_rows.row(k).data(), rec_terms.row(k).data());
      }
      k_done = k;
      time_record += seconds_since(tick);
      if (k % 100 == 0 && !progress.is_none()) {
        py::gil_scoped_acquire acquire;
        progress(k, n);
      }
      if (k % 100 == 0) {
        py::gil_scoped_acquire acquire;
        if (PyErr_CheckSignals() != 0) throw py::error_already_set();
      }
      if (k == N) break;

      // -- integrate to the next sample under the held command (integrate_sample, _rk_step)
      tick = std::chrono::steady_clock::now();
      VectorXd k1 = qdd;
      for (int s = 0; s < substeps; ++s) {
        if (s) k1 = plant.acceleration(q, v, u, scratch);
        if (method == "euler") {
          VectorXd v1 = v + h * k1;
          q = q + h * v1;
          v = v1;
        } else if (method == "rk2") {
          VectorXd qm = q + 0.5 * h * v, vm = v + 0.5 * h * k1;
          VectorXd am = plant.acceleration(qm, vm, u, scratch);
          q = q + h * vm;
          v = v + h * am;
        } else {
          const double hh = 0.5 * h;
          VectorXd v2 = v + hh * k1;
          VectorXd a2 = plant.acceleration(q + hh * v, v2, u, scratch);
          VectorXd v3 = v + hh * a2;
          VectorXd a3 = plant.acceleration(q + hh * v2, v3, u, scratch);
          VectorXd v4 = v + h * a3;
          VectorXd a4 = plant.acceleration(q + h * v3, v4, u, scratch);
          VectorXd q_new = q + (h / 6.0) * (v + 2.0 * (v2 + v3) + v4);
          VectorXd v_new = v + (h / 6.0) * (k1 + 2.0 * (a2 + a3) + a4);
          q = q_new;
          v = v_new;
        }
      }
      time_plant += seconds_since(tick);
      // -- divergence (sim.divergence)
      if (!(q.allFinite() && v.allFinite()) || v.cwiseAbs().maxCoeff() > divergence_speed) {
        status = "diverged";
        message = "diverged at t = " + fmt3((k + 1) * control_period) + " s (a rate exceeded " + fmtg(divergence_speed) +
                  " or became non-finite)";
        break;
      }
      if (prepared.constraint_error > divergence_drift) {
        char buf[64];
        std::snprintf(buf, sizeof buf, "%.3g", prepared.constraint_error);
        status = "diverged";
        message = "diverged at t = " + fmt3(k * control_period) + " s (the exact grasps drifted " + buf +
                  " m, beyond divergence_drift = " + fmtg(divergence_drift) + " m)";
        break;
      }
      const std::string singular = plant.coordinate_singularity(q);
      if (!singular.empty()) {
        status = "diverged";
        message = "diverged at t = " + fmt3((k + 1) * control_period) + " s: " + singular;
        break;
      }
      u_held = u;
    }
  }
  const double time_loop = seconds_since(loop_start);
  const int m = k_done + 1;
  py::dict out;
  py::dict timing;
  timing["plant"] = time_plant;
  timing["plant_kinematics"] = plant.time_kinematics;
  timing["plant_kkt"] = plant.time_kkt;
  timing["controller"] = time_controller;
  timing["record"] = time_record;
  timing["loop"] = time_loop;
  out["timing"] = timing;
  out["status"] = status;
  out["message"] = message;
  out["k_done"] = k_done;
  const std::pair<const char *, RowMatrixXd *> records[] = {
      {"q", &rec_q}, {"v", &rec_v}, {"qdd", &rec_qdd}, {"u", &rec_u}, {"u_cmd", &rec_ucmd}, {"contact_force", &rec_fc},
      {"contact_force_estimate", &rec_est}, {"constraint_drift", &rec_drift}, {"ee_pose", &rec_eep},
      {"ee_velocity", &rec_eev}, {"ee_acceleration", &rec_eea}, {"rows", &rec_rows}, {"residual_terms", &rec_terms},
      {"grasp_force", &rec_fe}, {"contact_points", &rec_cp}, {"object", &rec_obj}};
  for (const auto & rec : records) out[rec.first] = RowMatrixXd(rec.second->topRows(std::min<Eigen::Index>(m, rec.second->rows())));
  out["controller_times"] = VectorXd(controller_times.head(m));
  out["final_q"] = q;
  out["final_v"] = v;
  out["controller_state"] = state_in;
  if (!sensors.ideal && sensors.delay > 0 && k_done > 0) out["sensor_state"] = sensors.delay_line(k_started);
  out["u_held"] = u_held;
  return out;
}

// The engine's own model, rebuilt from ``spec`` (Plant.engine_spec's "model"), evaluated at (q, v) as the loop
// evaluates it (dynamics_terms): M, the nonlinear terms and every frame's placement, LOCAL_WORLD_ALIGNED Jacobian
// and classical acceleration. For tests/test_engine.py, which holds it to the Python model it is rebuilt from.
py::dict model_terms(const py::dict & spec, const VectorXd & q, const VectorXd & v) {
  Model model = build_model(spec);
  Data data(model);
  if (q.size() != model.nq || v.size() != model.nv) throw std::invalid_argument("model_terms: q or v of the wrong size");
  const VectorXd zero = VectorXd::Zero(model.nv);
  dynamics_terms(model, data, q, v, zero);
  py::list placements, jacobians, accelerations;
  MatrixXd J(6, model.nv);
  for (std::size_t f = 0; f < model.frames.size(); ++f) {
    const auto fid = static_cast<pinocchio::FrameIndex>(f);
    placements.append(Eigen::Matrix4d(data.oMf[fid].toHomogeneousMatrix()));
    J.setZero();
    pinocchio::getFrameJacobian(model, data, fid, LWA, J);
    jacobians.append(MatrixXd(J));
    accelerations.append(Eigen::Matrix<double, 6, 1>(pinocchio::getFrameClassicalAcceleration(model, data, fid, LWA).toVector()));
  }
  py::dict out;
  out["M"] = symmetric_mass_matrix(data);
  out["nle"] = VectorXd(data.nle);
  out["placements"] = placements;
  out["jacobians"] = jacobians;
  out["accelerations"] = accelerations;
  return out;
}

// A float table as CSV rows, each value as Python's "%.<precision>g" % value gives it (std::to_chars with a
// precision is specified as printf's %g in the C locale; NaN of either sign is "nan", as Python writes it)
py::bytes format_rows(py::array_t<double, py::array::c_style | py::array::forcecast> table, int precision) {
  if (table.ndim() != 2) throw std::invalid_argument("format_rows: the table must be 2-D");
  auto r = table.unchecked<2>();
  const py::ssize_t rows = r.shape(0), cols = r.shape(1);
  std::string out;
  {
    py::gil_scoped_release release;
    out.reserve(static_cast<std::size_t>(rows * cols * (precision + 8)));
    char buf[64];
    for (py::ssize_t i = 0; i < rows; ++i) {
      for (py::ssize_t j = 0; j < cols; ++j) {
        if (j) out.push_back(',');
        const double x = r(i, j);
        if (std::isnan(x)) {
          out.append("nan");
          continue;
        }
        auto res = std::to_chars(buf, buf + sizeof buf, x, std::chars_format::general, precision);
        out.append(buf, res.ptr);
      }
      out.push_back('\n');
    }
  }
  return py::bytes(out);
}

}  // namespace micbench_engine

PYBIND11_MODULE(_engine, m) {
  using namespace micbench_engine;
  m.doc() = "micbench's compiled loop (see micbench/fastloop.py)";
  m.def("run", &run, py::arg("plant"), py::arg("controller"), py::arg("loop"), py::arg("progress") = py::none(),
        "Run the sampled loop; returns the per-sample records as arrays (see micbench.fastloop.simulate_compiled).");
  m.def("model_terms", &model_terms, py::arg("spec"), py::arg("q"), py::arg("v"),
        "The engine's model rebuilt from a model spec, at (q, v): M, nle, every frame's placement, Jacobian and acceleration.");
  m.def("format_rows", &format_rows, py::arg("table"), py::arg("precision") = 10,
        "CSV rows of a 2-D float table, byte for byte numpy.savetxt(fmt='%.<precision>g', delimiter=',').");
  m.attr("pinocchio_version") = PINOCCHIO_VERSION;
  // "path=sha256[:16];..." of the Python files this engine mirrors, as setup.py found them (micbench.fastloop
  // refuses the engine when one has changed since); empty for a build outside setup.py
  m.attr("mirrored_sources") = MICBENCH_MIRRORED_SOURCES;
}
