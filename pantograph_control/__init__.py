"""pantograph_control: robust trajectory-tracking control of a 3D translational pantograph.

Implements and extends: dynamic modelling of the 3D pantograph with decoupled translational
motion, its lumped-mass nominal plant, and the IPID, NRIC and FFOPID controllers in the
nonlinear H-infinity framework. See README.md and docs/.
"""

__version__ = "0.1.0"
