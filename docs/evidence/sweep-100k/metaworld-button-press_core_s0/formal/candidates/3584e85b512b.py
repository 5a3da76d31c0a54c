import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    first_obj_pos_to_target_pos_y_temperature = 0.1010
    first_obj_pos_to_target_pos_y_weight = 0.0175
    first_obj_pos_to_target_pos_y = first_obj_pos_to_target_pos_y_weight * np.exp(-np.abs(first_obj_pos[1] - target_pos[1]) / first_obj_pos_to_target_pos_y_temperature)
    hand_pos_to_target_pos_temperature = 0.3933
    hand_pos_to_target_pos_weight = 0.4823
    hand_pos_to_target_pos = hand_pos_to_target_pos_weight * np.exp(-np.linalg.norm(hand_pos - target_pos) / hand_pos_to_target_pos_temperature)
    action_effort_weight = 0.0479
    action_effort = -action_effort_weight * np.mean(np.square(action))
    total = first_obj_pos_to_target_pos_y + hand_pos_to_target_pos + action_effort
    return total, {"first_obj_pos_to_target_pos_y": first_obj_pos_to_target_pos_y, "hand_pos_to_target_pos": hand_pos_to_target_pos, "action_effort": action_effort}
