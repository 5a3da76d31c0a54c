import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    hand_pos_to_first_obj_pos_temperature = 0.1087
    hand_pos_to_first_obj_pos_weight = 0.2032
    hand_pos_to_first_obj_pos = hand_pos_to_first_obj_pos_weight * np.exp(-np.linalg.norm(hand_pos - first_obj_pos) / hand_pos_to_first_obj_pos_temperature)
    hand_pos_to_target_pos_x_temperature = 0.0226
    hand_pos_to_target_pos_x_weight = 0.2966
    hand_pos_to_target_pos_x = hand_pos_to_target_pos_x_weight * np.exp(-np.abs(hand_pos[0] - target_pos[0]) / hand_pos_to_target_pos_x_temperature)
    action_effort_weight = 0.0118
    action_effort = -action_effort_weight * np.mean(np.square(action))
    total = hand_pos_to_first_obj_pos + hand_pos_to_target_pos_x + action_effort
    return total, {"hand_pos_to_first_obj_pos": hand_pos_to_first_obj_pos, "hand_pos_to_target_pos_x": hand_pos_to_target_pos_x, "action_effort": action_effort}
