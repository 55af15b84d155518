"""DMX out: a show's channel tracks (`controller.show_channels`) sampled to DMX levels and sent each frame over
Art-Net (`artnet`, ArtDmx on UDP 6454) or sACN (`e131`, E1.31 on UDP 5568, unicast or multicast), from the
player's tick (`output.DmxOutput.on_tick`), with a last frame of each channel's ``on_stop`` value when the play
ends, is interrupted or faults."""
