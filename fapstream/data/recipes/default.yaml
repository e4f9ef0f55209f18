# fapstream default key-expression recipes (a bank like the paper's 30 key models).
#
# Each expression is a weighted sum of a rig's action units (FACS ids of fapstream/face/aus.py).
# A sided unit named without a side (AU12) means both sides (AU12_L + AU12_R); AU12_L is the face's
# own left only. A unit the rig does not provide is skipped with a warning. Weights are fractions of
# the rig's full-strength unit (1.0 = the strongest plausible activation).
#
# `fap2` and `fap1` say which expression a high-level FAP selects: FAP 2 expression_select 1-6 and
# FAP 1 viseme_select 1-14 (0 is the neutral face).
version: 1
name: default

expressions:
  # the six basic emotions (EMFACS), at two intensities
  joy_low:        {AU6: 0.35, AU12: 0.5}
  joy_high:       {AU6: 0.9, AU12: 1.0, AU25: 0.5, AU26: 0.15}
  sadness_low:    {AU1: 0.5, AU4: 0.3, AU15: 0.4}
  sadness_high:   {AU1: 1.0, AU4: 0.6, AU15: 0.9, AU17: 0.5, AU43: 0.15}
  anger_low:      {AU4: 0.6, AU7: 0.4, AU24: 0.4}
  anger_high:     {AU4: 1.0, AU5: 0.5, AU7: 0.7, AU23: 0.8, AU24: 0.5, AU10: 0.3, AU17: 0.3}
  fear_low:       {AU1: 0.5, AU2: 0.3, AU4: 0.3, AU5: 0.5, AU20: 0.3}
  fear_high:      {AU1: 1.0, AU2: 0.7, AU4: 0.5, AU5: 1.0, AU7: 0.3, AU20: 0.8, AU25: 0.6, AU26: 0.4}
  disgust_low:    {AU9: 0.5, AU10: 0.4, AU15: 0.2}
  disgust_high:   {AU4: 0.3, AU9: 1.0, AU10: 0.9, AU15: 0.5, AU16: 0.4, AU17: 0.3}
  surprise_low:   {AU1: 0.5, AU2: 0.5, AU5: 0.5, AU26: 0.3}
  surprise_high:  {AU1: 1.0, AU2: 1.0, AU5: 1.0, AU25: 0.6, AU26: 0.8}

  # the 14 MPEG-4 visemes
  viseme_PP:      {AU24: 0.7, AU23: 0.3}                       # p b m: lips pressed
  viseme_FF:      {AU10: 0.4, AU28: 0.4, AU26: 0.1}            # f v: lower lip to the upper teeth
  viseme_TH:      {AU25: 0.5, AU26: 0.25}                      # T D: tongue between the teeth
  viseme_DD:      {AU25: 0.5, AU26: 0.25, AU20: 0.2}           # t d
  viseme_kk:      {AU25: 0.5, AU26: 0.35}                      # k g
  viseme_CH:      {AU22: 0.7, AU18: 0.3, AU25: 0.5, AU26: 0.2} # tS dZ S: rounded, protruded
  viseme_SS:      {AU20: 0.4, AU12: 0.2, AU25: 0.5, AU26: 0.1} # s z: teeth close, lips spread
  viseme_nn:      {AU25: 0.5, AU26: 0.25}                      # n l
  viseme_RR:      {AU18: 0.5, AU22: 0.3, AU25: 0.3, AU26: 0.15} # r
  viseme_aa:      {AU25: 0.8, AU26: 0.9, AU27: 0.2}            # A: wide open
  viseme_E:       {AU20: 0.4, AU12: 0.2, AU25: 0.6, AU26: 0.45} # e
  viseme_ih:      {AU20: 0.5, AU12: 0.3, AU25: 0.5, AU26: 0.25} # I
  viseme_oh:      {AU22: 0.6, AU18: 0.3, AU25: 0.6, AU26: 0.6} # Q: rounded open
  viseme_ou:      {AU18: 0.9, AU22: 0.4, AU26: 0.15}           # U: tight rounded

  # one-sided expressions (the reason the solver splits the face into regions)
  smirk_left:     {AU12_L: 0.8, AU14_L: 0.5}
  smirk_right:    {AU12_R: 0.8, AU14_R: 0.5}
  wink_left:      {AU43_L: 1.0, AU6_L: 0.3, AU12_L: 0.2}
  wink_right:     {AU43_R: 1.0, AU6_R: 0.3, AU12_R: 0.2}
  brow_up_left:   {AU1_L: 0.8, AU2_L: 1.0}
  brow_up_right:  {AU1_R: 0.8, AU2_R: 1.0}
  sneer_left:     {AU9_L: 0.8, AU10_L: 0.8}
  sneer_right:    {AU9_R: 0.8, AU10_R: 0.8}

  # mixtures
  happy_surprise: {AU1: 0.7, AU2: 0.7, AU5: 0.5, AU6: 0.6, AU12: 0.8, AU25: 0.6, AU26: 0.5}
  angry_disgust:  {AU4: 0.8, AU7: 0.5, AU9: 0.7, AU10: 0.6, AU17: 0.4}
  blink:          {AU43: 1.0}
  cheek_puff:     {AU34: 0.8, AU24: 0.5}

fap2:
  1: joy_high
  2: sadness_high
  3: anger_high
  4: fear_high
  5: disgust_high
  6: surprise_high

fap1:
  1: viseme_PP
  2: viseme_FF
  3: viseme_TH
  4: viseme_DD
  5: viseme_kk
  6: viseme_CH
  7: viseme_SS
  8: viseme_nn
  9: viseme_RR
  10: viseme_aa
  11: viseme_E
  12: viseme_ih
  13: viseme_oh
  14: viseme_ou
