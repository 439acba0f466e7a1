mod protocol;
mod serial;
mod sim;
