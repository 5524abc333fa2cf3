# expect: rerun
rerun: record-everything
