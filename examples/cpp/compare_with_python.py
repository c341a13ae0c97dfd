"""Run the loop of examples/cpp/arm_lbmpc.cpp again through the Python package and compare the applied inputs.

    python examples/cpp/compare_with_python.py MODEL.safetensors TRACE.json [--tolerance 1e-9]

TRACE.json is what `arm_lbmpc MODEL --trace TRACE.json` wrote: the reference samples it used and the inputs it
applied. The same controller (lbmpc.Controller with default MpcSettings and the same LSTM) on the same plant (the
nominal arm perturbed by 20 %, seed 0, no noise) must apply the same inputs: a program compiled with other flags
than the core (the example is built with the consumer's defaults, the core with -march=native) that reads the
core's objects at the wrong offsets or frees them with the wrong allocator does not. Exit status 1 on a mismatch.
"""

import argparse
import json
import sys

import numpy as np

import lbmpc


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("model")
    parser.add_argument("trace")
    parser.add_argument("--tolerance", type=float, default=1e-9, help="largest allowed |u_cpp - u_python| [N m]")
    args = parser.parse_args()

    with open(args.trace) as f:
        trace = json.load(f)
    reference = np.array(trace["reference"])
    cpp_inputs = np.array(trace["inputs"])
    nominal = lbmpc.FlexibleArm(lbmpc.ArmParams())
    plant = lbmpc.FlexibleArm(lbmpc.ArmParams().perturbed(trace["plant_level"], trace["plant_seed"]))
    settings = lbmpc.MpcSettings()
    controller = lbmpc.Controller(nominal=nominal, settings=settings, residual=lbmpc.Lstm.load(args.model))

    x = np.zeros(nominal.nx)
    controller.reset(x, np.zeros(2))
    inputs = np.empty_like(cpp_inputs)
    for k in range(len(cpp_inputs)):
        inputs[k] = controller.step(x, reference[k + 1 : k + 1 + settings.horizon])
        x = plant.step(x, inputs[k], trace["dt"])

    difference = float(np.max(np.abs(inputs - cpp_inputs)))
    identical = bool(np.array_equal(inputs, cpp_inputs))
    print(
        f"C++ example vs Python: {len(inputs)} steps, largest input difference {difference:.3g} N m "
        f"({'bit-identical' if identical else 'not bit-identical'}; tolerance {args.tolerance:g})"
    )
    return 0 if difference <= args.tolerance else 1


if __name__ == "__main__":
    sys.exit(main())
