import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    first_obj_pos_to_target_pos_temperature = 0.0878
    first_obj_pos_to_target_pos_weight = 0.0786
    first_obj_pos_to_target_pos = first_obj_pos_to_target_pos_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / first_obj_pos_to_target_pos_temperature)
    hand_pos_to_first_obj_pos_y_temperature = 0.1147
    hand_pos_to_first_obj_pos_y_weight = 0.3726
    hand_pos_to_first_obj_pos_y = hand_pos_to_first_obj_pos_y_weight * np.exp(-np.abs(hand_pos[1] - first_obj_pos[1]) / hand_pos_to_first_obj_pos_y_temperature)
    hand_pos_to_target_pos_x_temperature = 0.3779
    hand_pos_to_target_pos_x_weight = 0.0486
    hand_pos_to_target_pos_x = hand_pos_to_target_pos_x_weight * np.exp(-np.abs(hand_pos[0] - target_pos[0]) / hand_pos_to_target_pos_x_temperature)
    action_effort_weight = 0.0136
    action_effort = -action_effort_weight * np.mean(np.square(action))
    total = first_obj_pos_to_target_pos + hand_pos_to_first_obj_pos_y + hand_pos_to_target_pos_x + action_effort
    return total, {"first_obj_pos_to_target_pos": first_obj_pos_to_target_pos, "hand_pos_to_first_obj_pos_y": hand_pos_to_first_obj_pos_y, "hand_pos_to_target_pos_x": hand_pos_to_target_pos_x, "action_effort": action_effort}
