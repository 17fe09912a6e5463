"""The MuA-Ori model: designs, module library, kinematics, state diagram, hydraulics."""
