# A small valve catalogue for sizing studies: ratings per metering edge; prices are
# illustrative cost units (what a study compares is their ratio), not a vendor's list.
valves:
  - {name: 25 l/min (the thesis's Parker D1FPE50), rated_flow_l_min: 25, rated_drop_mpa: 3.5, bandwidth_hz: 80, price: 1800}
  - {name: 40 l/min, rated_flow_l_min: 40, rated_drop_mpa: 3.5, bandwidth_hz: 65, price: 2600}
  - {name: 60 l/min, rated_flow_l_min: 60, rated_drop_mpa: 3.5, bandwidth_hz: 50, price: 3600}
