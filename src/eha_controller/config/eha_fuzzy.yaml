name: eha_fuzzy
type: sugeno
and_method: min
or_method: max
defuzz_method: wtaver
inputs:
- name: error
  range: [0.0, 0.12]
  mfs:
  - name: large
    type: gauss2mf
    params: [0.000231551, 0.001, 0.12, 0.12]
  - name: medium
    type: gaussmf
    params: [8.88917e-05, 0.000334979]
  - name: small
    type: gaussmf
    params: [2.37619e-05, 0.000101186]
  - name: verysmall
    type: gaussmf
    params: [2.49952e-05, 0.0]
outputs:
- name: Kp
  range: [585.0, 1250.0]
  mfs:
  - name: low
    type: constant
    params: [585.0]
  - name: average
    type: constant
    params: [750.0]
  - name: high
    type: constant
    params: [1000.0]
  - name: veryhigh
    type: constant
    params: [1250.0]
rules:
- if:
  - {input: error, mf: large}
  then: {Kp: low}
  weight: 1.0
  connection: and
- if:
  - {input: error, mf: medium}
  then: {Kp: average}
  weight: 1.0
  connection: and
- if:
  - {input: error, mf: small}
  then: {Kp: high}
  weight: 1.0
  connection: and
- if:
  - {input: error, mf: verysmall}
  then: {Kp: veryhigh}
  weight: 1.0
  connection: and
