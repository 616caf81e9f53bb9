# omni_msgs/OmniButtonEvent, published by the omni_common Touch driver on
# /phantom/button: 1 while a stylus button is held, else 0.
int32 grey_button
int32 white_button
