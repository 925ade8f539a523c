# Status of the RS232 link to the Infranor SMT-BD1 amplifier.
std_msgs/Header header          # stamp: time of the report
string port                     # serial device path
string state                    # unconfigured | inactive | active | fault | finalized
float64 command_rate            # achieved speed-command rate over the last report period [Hz]
uint16 last_word                # last speed word written to the wire [bits]
float64 command_to_wire_latency # newest demand received -> its frame written, mean [s]
uint32 frames_sent              # CV frames written since configure
uint32 prompt_timeouts          # frames whose ':' prompt did not arrive in time
uint32 errors                   # link errors (timeouts after retries, garbage, disconnects)
string last_error               # text of the last error, empty when none
