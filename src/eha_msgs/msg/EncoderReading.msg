# Load position read from the Gurley ISC3N encoder card (50 nm linear scale).
std_msgs/Header header   # stamp: time the counter was read (sim backend: the
                         # simulator count's stamp); frame_id: eha_load
float64 position         # load position [m], signed, continuous across counter wrap
uint32 raw_count         # the card's 32-bit counter exactly as read [counts]
float64 resolution       # scale resolution [m/count], 50e-9 for the upgraded scale
