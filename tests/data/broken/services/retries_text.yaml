# expect: command_retries
command_retries: many
