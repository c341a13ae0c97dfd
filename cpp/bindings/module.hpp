#pragma once
// Declarations shared by the binding files of lbmpc._core. Bindings only declare; logic lives in cpp/src.
#include <pybind11/pybind11.h>

namespace lbmpc::bindings {

void bind_arm(pybind11::module_& m);         ///< ArmParams, FlexibleArm (bind_arm.cpp)
void bind_lstm(pybind11::module_& m);        ///< Lstm (bind_lstm.cpp)
void bind_residual(pybind11::module_& m);    ///< FeatureLayout, FEATURE_SETS, LSTM_LIMITS (bind_residual.cpp)
void bind_controller(pybind11::module_& m);  ///< MpcSettings, Controller (bind_controller.cpp)
void bind_reference(pybind11::module_& m);   ///< ReferenceMotionSettings, ReferenceMotion, ReferenceMotionPlanner

}  // namespace lbmpc::bindings
