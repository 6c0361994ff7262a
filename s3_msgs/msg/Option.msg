# One free-form request option, e.g. key "retargeters", value "direction,position".
string key
string value
