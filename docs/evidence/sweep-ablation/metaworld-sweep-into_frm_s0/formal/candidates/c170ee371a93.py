import numpy as np


def reward_function(observation, action, target_pos):
    # the task, as read: green_cube to target
    first_obj_pos = observation[4:7]  # green cube
    green_cube_to_target_temperature = 0.1
    green_cube_to_target_weight = 0.9999
    green_cube_to_target = green_cube_to_target_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / green_cube_to_target_temperature)
    total = green_cube_to_target
    return total, {"green_cube_to_target": green_cube_to_target}
