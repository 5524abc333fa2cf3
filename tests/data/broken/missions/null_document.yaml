# expect: mapping
~
