#!/usr/bin/env python3
"""Build the catalogue's Franka Emika Panda (src/domain/robot/catalogue/panda.json), run by hand:

    scripts/catalogue/panda.py TASKPLACE_BIN

scripts/catalogue/panda.urdf is example-robot-data 6.0.0's robots/panda_description/urdf/panda.urdf,
unmodified: the URDF that xacro makes of franka_ros' franka_description panda.urdf.xacro with the hand
(Apache-2.0, Franka Emika GmbH; example-robot-data's panda_description/LICENSE). The script imports it
with `taskplace robots import --tip panda_hand_tcp`: the seven arm joints, the flange, the hand and both
fingers (held closed, at zero) merged into link 7, the tool point at the hand's TCP between the fingers.
No Python package is needed.
"""
import json
import math
import pathlib
import subprocess
import sys


def main():
    binary = sys.argv[1]
    here = pathlib.Path(__file__).resolve().parent
    catalogue = here.parent.parent / "src" / "domain" / "robot" / "catalogue"
    path = here / "panda.urdf"
    robot = json.loads(subprocess.run([binary, "robots", "import", str(path), "--tip", "panda_hand_tcp",
                                       "--name", "panda"], check=True, capture_output=True, text=True).stdout)
    # Franka's "ready" pose (franka_ros' move_to_start): elbow up, hand pointing down.
    robot["home"] = [0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4]
    robot["description"] = (
        "Franka Emika Panda with its hand: the 7 arm joints with the limits, velocities, efforts and link "
        "inertials of franka_description's panda URDF (as example-robot-data 6.0.0 ships it, "
        "scripts/catalogue/panda.urdf); the flange, the hand and its two fingers (held closed) are merged "
        "into link 7, and the tool point is the hand's TCP (panda_hand_tcp, 0.1034 m beyond the flange). "
        "A redundant arm: position-only IK uses the null-space term toward home (see the README).")
    robot["source"] = ("frankaemika/franka_ros franka_description robots/panda (Apache-2.0), via "
                       "example-robot-data 6.0.0 robots/panda_description/urdf/panda.urdf")
    (catalogue / "panda.json").write_text(json.dumps(robot, indent=2, ensure_ascii=False) + "\n")


if __name__ == "__main__":
    main()
