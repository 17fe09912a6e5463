"""Plants for the simulator tests: the shipped library, or its piecewise-linear form."""
from muaori_ros.model.actuator import Actuator
from muaori_ros.model.design import parse_design
from muaori_ros.model.library import load_library
from sim_driver.cavity import piecewise_linear_library
from sim_driver.parameters import PlantParameters, water_compliance
from sim_driver.plant import Plant

TWELVE = "[" + ";".join(["2//1", "3\\\\4", "4//2", "K//"] * 3) + "]"
FIFTEEN = "[" + ";".join(["2//1", "3\\\\4", "4//2", "K//", "3//6"] * 3) + "]"
RIGID_WATER = {"node_compliance_ml_per_kpa": water_compliance(2.0)}   # R C about 6 us


LIBRARY = load_library()
LINEAR_LIBRARY = piecewise_linear_library(LIBRARY)


def actuator(design="[2//3;4//6]", linear=False):
    return Actuator(parse_design(design), LINEAR_LIBRARY if linear else LIBRARY)


def plant(design="[2//3;4//6]", linear=False, seed=1, **options):
    options.setdefault("syringe_capacity_ml", 2000.0)   # never the limit unless a test says
    options.setdefault("syringe_fill_ml", 1000.0)
    return Plant(actuator(design, linear), PlantParameters(**options), seed=seed)
