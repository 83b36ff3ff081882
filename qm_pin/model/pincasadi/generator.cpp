// qm-pin pincasadi generator: Pinocchio's own algorithms, run on casadi::SX, saved as
// casadi::Function files.
//
//   qm_pin_pincasadi_gen URDF ROOT OUT_DIR [FRAME ...]
//
// URDF     path of the URDF file
// ROOT     "free-flyer" (JointModelFreeFlyer root joint) or "fixed" (no root joint)
// OUT_DIR  existing folder; receives aba.casadi, rnea.casadi, crba.casadi, nle.casadi,
//          integrate.casadi, difference.casadi and frame_<i>.casadi for the i-th FRAME
//
// The ModelTpl<double> parsed by Pinocchio's URDF parser is cast to ModelTpl<casadi::SX>
// and every algorithm below is Pinocchio's template evaluated on SX symbols:
//   aba(q, v, tau) -> a            forward dynamics   a = M(q)^-1 (tau - b(q, v))
//   rnea(q, v, a) -> tau           inverse dynamics   tau = M(q) a + b(q, v)
//   crba(q) -> M                   joint-space inertia (both triangles filled)
//   nle(q, v) -> b                 Coriolis, centrifugal and gravity terms
//   integrate(q, v) -> q_next      q (+) v on the configuration manifold
//   difference(q0, q1) -> v        q1 (-) q0
//   frame_<i>(q) -> p_W (3), R_WF (3x3), J_W (6 x nv), J_F (6 x nv)
//       placement of frame F in the world and its Jacobian, [linear; angular], in the
//       LOCAL_WORLD_ALIGNED (J_W) and LOCAL (J_F) reference frames.
//
// pinocchio/autodiff/casadi.hpp must be the first Pinocchio header.
#include <pinocchio/autodiff/casadi.hpp>

#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/parsers/urdf.hpp>

#include <exception>
#include <iostream>
#include <string>
#include <vector>

namespace
{
  using SX = casadi::SX;
  using ADModel = pinocchio::ModelTpl<SX>;
  using ADData = pinocchio::DataTpl<SX>;
  using VectorAD = Eigen::Matrix<SX, Eigen::Dynamic, 1>;
  using MatrixAD = Eigen::Matrix<SX, Eigen::Dynamic, Eigen::Dynamic>;

  template<typename Derived>
  SX to_sx(const Eigen::MatrixBase<Derived> & m)
  {
    SX out(m.rows(), m.cols());
    pinocchio::casadi::copy(m, out);
    return out;
  }

  VectorAD to_eigen(const SX & s)
  {
    VectorAD out(s.size1());
    pinocchio::casadi::copy(s, out);
    return out;
  }

  void save(
    const std::string & dir,
    const std::string & name,
    const std::vector<SX> & in,
    const std::vector<SX> & out,
    const std::vector<std::string> & in_names,
    const std::vector<std::string> & out_names)
  {
    casadi::Function f(name, in, out, in_names, out_names);
    f.save(dir + "/" + name + ".casadi");
  }

  pinocchio::Model parse(const std::string & urdf, const std::string & root)
  {
    pinocchio::Model model;
    if (root == "free-flyer")
      pinocchio::urdf::buildModel(urdf, pinocchio::JointModelFreeFlyer(), model);
    else if (root == "fixed")
      pinocchio::urdf::buildModel(urdf, model);
    else
      throw std::invalid_argument("unknown root joint '" + root + "' (free-flyer or fixed)");
    return model;
  }

  void dynamics(const ADModel & model, const std::string & dir)
  {
    ADData data(model);
    const SX q = SX::sym("q", model.nq), v = SX::sym("v", model.nv);
    const SX a = SX::sym("a", model.nv), tau = SX::sym("tau", model.nv);
    const VectorAD q_ad = to_eigen(q), v_ad = to_eigen(v);
    const VectorAD a_ad = to_eigen(a), tau_ad = to_eigen(tau);

    pinocchio::aba(model, data, q_ad, v_ad, tau_ad);
    save(dir, "aba", {q, v, tau}, {to_sx(data.ddq)}, {"q", "v", "tau"}, {"a"});

    pinocchio::rnea(model, data, q_ad, v_ad, a_ad);
    save(dir, "rnea", {q, v, a}, {to_sx(data.tau)}, {"q", "v", "a"}, {"tau"});

    pinocchio::crba(model, data, q_ad);
    MatrixAD M = data.M;
    M.triangularView<Eigen::StrictlyLower>() = M.transpose().triangularView<Eigen::StrictlyLower>();
    save(dir, "crba", {q}, {to_sx(M)}, {"q"}, {"M"});

    pinocchio::nonLinearEffects(model, data, q_ad, v_ad);
    save(dir, "nle", {q, v}, {to_sx(data.nle)}, {"q", "v"}, {"b"});
  }

  void configuration(const ADModel & model, const std::string & dir)
  {
    const SX q = SX::sym("q", model.nq), q1 = SX::sym("q1", model.nq);
    const SX v = SX::sym("v", model.nv);
    const VectorAD q_ad = to_eigen(q), q1_ad = to_eigen(q1), v_ad = to_eigen(v);
    VectorAD q_next(model.nq), dq(model.nv);
    pinocchio::integrate(model, q_ad, v_ad, q_next);
    save(dir, "integrate", {q, v}, {to_sx(q_next)}, {"q", "v"}, {"q_next"});
    pinocchio::difference(model, q_ad, q1_ad, dq);
    save(dir, "difference", {q, q1}, {to_sx(dq)}, {"q0", "q1"}, {"v"});
  }

  void frame(
    const ADModel & model, const std::string & dir, const std::string & frame_name, size_t index)
  {
    if (!model.existFrame(frame_name))
      throw std::invalid_argument("the model has no frame named '" + frame_name + "'");
    const pinocchio::FrameIndex id = model.getFrameId(frame_name);
    ADData data(model);
    const SX q = SX::sym("q", model.nq);
    const VectorAD q_ad = to_eigen(q);
    pinocchio::computeJointJacobians(model, data, q_ad);
    pinocchio::updateFramePlacements(model, data);
    ADData::Matrix6x J_W(6, model.nv), J_F(6, model.nv);
    J_W.setZero();
    J_F.setZero();
    pinocchio::getFrameJacobian(model, data, id, pinocchio::LOCAL_WORLD_ALIGNED, J_W);
    pinocchio::getFrameJacobian(model, data, id, pinocchio::LOCAL, J_F);
    const auto & oMf = data.oMf[id];
    save(
      dir, "frame_" + std::to_string(index), {q},
      {to_sx(oMf.translation()), to_sx(oMf.rotation()), to_sx(J_W), to_sx(J_F)}, {"q"},
      {"p_W", "R_WF", "J_W", "J_F"});
  }
} // namespace

int main(int argc, char ** argv)
{
  if (argc < 4)
  {
    std::cerr << "usage: " << argv[0] << " URDF ROOT OUT_DIR [FRAME ...]\n";
    return 2;
  }
  try
  {
    const std::string dir = argv[3];
    const ADModel model = parse(argv[1], argv[2]).cast<SX>();
    dynamics(model, dir);
    configuration(model, dir);
    for (int i = 4; i < argc; ++i)
      frame(model, dir, argv[i], static_cast<size_t>(i - 4));
  }
  catch (const std::exception & exc)
  {
    std::cerr << "error: " << exc.what() << "\n";
    return 1;
  }
  return 0;
}
