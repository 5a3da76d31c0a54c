import numpy as np


def reward_function(observation, action, target_pos):
    # the task, as read: red_button to target
    first_obj_pos = observation[4:7]  # red button
    red_button_to_target_temperature = 0.03333
    red_button_to_target_weight = 0.7142
    red_button_to_target = red_button_to_target_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / red_button_to_target_temperature)
    red_button_to_target_vertical_temperature = 0.01667
    red_button_to_target_vertical_weight = 0.2856
    red_button_to_target_vertical = red_button_to_target_vertical_weight * np.exp(-np.abs(first_obj_pos[2] - target_pos[2]) / red_button_to_target_vertical_temperature)
    total = red_button_to_target + red_button_to_target_vertical
    return total, {"red_button_to_target": red_button_to_target, "red_button_to_target_vertical": red_button_to_target_vertical}
