import numpy as np


def reward_function(observation, action, target_pos):
    # the task, as read: green_cube to target
    hand_pos = observation[0:3]  # hand
    first_obj_pos = observation[4:7]  # green cube
    hand_to_green_cube_temperature = 0.8
    hand_to_green_cube_weight = 0.0908
    hand_to_green_cube = hand_to_green_cube_weight * np.exp(-np.linalg.norm(hand_pos - first_obj_pos) / hand_to_green_cube_temperature)
    green_cube_to_target_temperature = 0.8
    green_cube_to_target_weight = 0.9090
    green_cube_to_target = green_cube_to_target_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / green_cube_to_target_temperature)
    total = hand_to_green_cube + green_cube_to_target
    return total, {"hand_to_green_cube": hand_to_green_cube, "green_cube_to_target": green_cube_to_target}
