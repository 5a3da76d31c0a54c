import numpy as np


def reward_function(observation, action, target_pos):
    # the task, as read: red_button to target
    hand_pos = observation[0:3]  # hand
    first_obj_pos = observation[4:7]  # red button
    hand_to_red_button_temperature = 6.4
    hand_to_red_button_weight = 0.2222
    hand_to_red_button = hand_to_red_button_weight * np.exp(-np.linalg.norm(hand_pos - first_obj_pos) / hand_to_red_button_temperature)
    red_button_to_target_temperature = 6.4
    red_button_to_target_weight = 0.5555
    red_button_to_target = red_button_to_target_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / red_button_to_target_temperature)
    red_button_to_target_vertical_temperature = 3.2
    red_button_to_target_vertical_weight = 0.2222
    red_button_to_target_vertical = red_button_to_target_vertical_weight * np.exp(-np.abs(first_obj_pos[2] - target_pos[2]) / red_button_to_target_vertical_temperature)
    total = hand_to_red_button + red_button_to_target + red_button_to_target_vertical
    return total, {"hand_to_red_button": hand_to_red_button, "red_button_to_target": red_button_to_target, "red_button_to_target_vertical": red_button_to_target_vertical}
